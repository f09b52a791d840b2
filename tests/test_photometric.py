"""L_tex: gradients reach the regressor head; the ground-truth mesh explains the image better
than a perturbed one (with a completer whose prior is "a hand is one colour")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from handtex.assets import load_asset
from training.models.regressor import Regressor
from training.photometric import (
    MeshTopology,
    crop_intrinsics,
    predicted_camera_vertices,
    subsample,
    texture_loss,
)
from training.synth.engine import SynthConfig, SyntheticHands
from training.texture.completer import CompleterConfig, TextureCompleter

TINY_COMPLETER = CompleterConfig(embed_exp=4, layers=1, heads=2, decoder_channels=[8, 8, 4, 4, 4])


class MeanColourCompleter(nn.Module):
    """The strongest texture prior: the whole texture is the mean observed colour."""

    def forward(self, uv, rgb, valid):
        w = valid.float()[..., None]
        mean = (rgb * w).sum(1) / w.sum(1).clamp_min(1.0)  # (B, 3)
        return mean[:, :, None, None].expand(-1, -1, 224, 224)


@pytest.fixture(scope="module")
def sample():
    torch.set_num_threads(1)
    ds = SyntheticHands(SynthConfig(count=4, occluder_prob=0.0), seed=123)
    return ds[1]


@pytest.fixture(scope="module")
def mesh():
    return MeshTopology(load_asset())


def test_gradient_reaches_head(mesh):
    torch.manual_seed(0)
    model = Regressor("tiny")
    completer = TextureCompleter(TINY_COMPLETER).eval().requires_grad_(False)
    image = torch.randint(0, 255, (2, 256, 256, 3), dtype=torch.uint8)
    out = model(image)
    verts = predicted_camera_vertices(out)
    # an untrained head's camera may put the hand off-crop: centre it (a constant shift)
    verts = verts - verts.detach().mean(1, keepdim=True) * torch.tensor([1.0, 1.0, 0.0])
    res = texture_loss(image, verts, crop_intrinsics(256), completer, mesh, max_samples=500)
    assert res.loss.isfinite() and res.region.sum() > 0
    res.loss.backward()
    grads = [p.grad for p in model.head.parameters() if p.grad is not None]
    assert grads and sum(g.abs().sum() for g in grads) > 0


def test_gt_mesh_beats_perturbed(sample, mesh):
    image = torch.from_numpy(sample.image)[None]
    k = torch.from_numpy(sample.intrinsics)[None]
    verts = torch.from_numpy(sample.vertices)[None]
    completer = MeanColourCompleter()
    gt = texture_loss(image, verts, k, completer, mesh).loss
    centre = verts.mean(1, keepdim=True)
    depth = float(centre[0, 0, 2])
    for shift in ([0.15, 0.0, 0.0], [0.0, -0.15, 0.0]):  # ~15% of the depth sideways
        moved = verts + torch.tensor(shift) * depth / 5
        assert texture_loss(image, moved, k, completer, mesh).loss > gt
    angle = np.deg2rad(25)
    rot = torch.tensor(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]],
        dtype=torch.float32,
    )
    rotated = (verts - centre) @ rot.T + centre
    assert texture_loss(image, rotated, k, completer, mesh).loss > gt


def test_vertex_gradient_is_finite(sample, mesh):
    image = torch.from_numpy(sample.image)[None]
    k = torch.from_numpy(sample.intrinsics)[None]
    verts = torch.from_numpy(sample.vertices)[None].clone().requires_grad_(True)
    texture_loss(image, verts, k, MeanColourCompleter(), mesh).loss.backward()
    assert verts.grad.isfinite().all() and verts.grad.abs().sum() > 0


def test_subsample_keeps_only_valid():
    uv = torch.rand(2, 50, 2)
    rgb = torch.rand(2, 50, 3)
    valid = torch.zeros(2, 50, dtype=torch.bool)
    valid[0, :40], valid[1, :5] = True, True
    u, r, v = subsample(uv, rgb, valid, 10, torch.Generator().manual_seed(0))
    assert u.shape == (2, 10, 2) and v[0].all() and v[1].sum() == 5


TRAINED = Path(__file__).resolve().parents[1] / "models" / "texture_prior.pt"


@pytest.mark.skipif(not TRAINED.exists(), reason="no trained completer committed yet")
def test_trained_completer_prefers_gt_mesh(sample, mesh):
    from training.stages.warmup import load_completer

    completer = load_completer(TRAINED)
    image = torch.from_numpy(sample.image)[None]
    k = torch.from_numpy(sample.intrinsics)[None]
    verts = torch.from_numpy(sample.vertices)[None]
    depth = float(verts[0, :, 2].mean())
    with torch.no_grad():
        gt = texture_loss(image, verts, k, completer, mesh).loss
        moved = texture_loss(
            image, verts + torch.tensor([0.03, 0, 0]) * depth, k, completer, mesh
        ).loss
    assert moved > gt


def test_camera_can_be_kept_out_of_the_texture_loss():
    torch.manual_seed(0)
    out = Regressor("tiny")(torch.zeros(1, 256, 256, 3, dtype=torch.uint8))
    out.cam_t.retain_grad()
    out.vertices.retain_grad()
    predicted_camera_vertices(out, camera_grad=False).sum().backward()
    assert out.cam_t.grad is None and out.vertices.grad is not None
