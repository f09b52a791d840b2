"""Augmentation keeps images, 2D keypoints, cameras and 3D geometry consistent."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from training.augment import AugmentConfig, AugmentDraw, apply, augment
from training.hand import HandLayer
from training.synth.engine import SynthConfig, SyntheticHands


@pytest.fixture(scope="module")
def synth():
    torch.set_num_threads(1)
    ds = SyntheticHands(SynthConfig(count=2, occluder_prob=0.0), seed=7)
    return ds, ds[0]


DRAWS = [
    AugmentDraw(1.2, np.deg2rad(35), np.array([4.0, -3.0]), np.ones(3)),
    AugmentDraw(0.8, np.deg2rad(-60), np.zeros(2), np.ones(3)),
]


def project(points, k):
    p = points @ k.T
    return p[:, :2] / p[:, 2:]


@pytest.mark.parametrize("d", DRAWS)
def test_keypoints_land_on_the_same_content(synth, d):
    _, sample = synth
    image = np.zeros_like(sample.image)
    for j, (x, y) in enumerate(sample.keypoints_2d[:, :2].astype(int)):  # one marker per joint
        if 3 <= x < 253 and 3 <= y < 253:
            image[y - 3 : y + 4, x - 3 : x + 4] = (40 + 10 * j, 255, 0)
    out = apply(dataclasses.replace(sample, image=image), d)
    for j, (x, y) in enumerate(out.keypoints_2d[:, :2]):
        x0, y0 = sample.keypoints_2d[j, :2].astype(int)
        if 3 <= x0 < 253 and 3 <= y0 < 253 and 2 <= x < 254 and 2 <= y < 254:
            assert out.image[int(y), int(x), 1] > 200, j


@pytest.mark.parametrize("d", DRAWS)
def test_3d_and_2d_agree_after_rotation(synth, d):
    ds, sample = synth
    out = apply(sample, d)
    np.testing.assert_allclose(
        project(out.keypoints_3d[:, :3], out.intrinsics), out.keypoints_2d[:, :2], atol=1e-2
    )
    # the rotated global orientation poses the same mesh as the rotated vertices
    layer = HandLayer(ds.asset)
    verts = (
        layer(
            torch.tensor(out.global_orient[None]),
            torch.tensor(out.hand_pose[None]),
            torch.tensor(out.betas[None]),
        )
        .vertices[0]
        .numpy()
        + out.cam_t
    )
    np.testing.assert_allclose(verts, out.vertices, atol=1e-4)
    assert out.hand_mask.shape == sample.hand_mask.shape and out.hand_mask.any()


def test_deterministic_per_seed_index_epoch(synth):
    _, sample = synth
    cfg = AugmentConfig()
    a, b = augment(sample, cfg, 0, 3, 1), augment(sample, cfg, 0, 3, 1)
    c = augment(sample, cfg, 0, 3, 2)
    assert np.array_equal(a.image, b.image) and not np.array_equal(a.image, c.image)
    assert augment(sample, AugmentConfig(enabled=False), 0, 3, 1) is sample
