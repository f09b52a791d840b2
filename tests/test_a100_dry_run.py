"""configs/a100.yaml's model sizes on the CPU, without HaMeR's weights: the `hamer-h`
regressor (ViT-H/16) and the paper's completer are built from that file's sections and take
one optimizer step each on a tiny synthetic batch, as the finetune (variant H: backbone and
completer frozen, L_base + lambda_tex L_tex) and warmup stages step. It shows the shapes and
losses fit at the real size. The hand asset is the committed Anny hand: a100.yaml's MANO
asset is the user's to build, and the asset changes only the hand layer, not the sizes.
Time and peak memory: bench/results/a100_dry_run.md (`pytest -m slow`; ~3 min on the loaded
2-core CPU here)."""

from __future__ import annotations

import logging
import resource
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from handtex.assets import load_asset
from training.check import parse_stage
from training.config import load_config
from training.data.torch_dataset import DataConfig, build_dataset, collate
from training.losses import base_loss
from training.models.regressor import Regressor
from training.photometric import MeshTopology, crop_intrinsics, predicted_camera_vertices
from training.stages.finetune import FinetuneModel, add_texture_term
from training.texture.completer import TextureCompleter, count_parameters
from training.texture.losses import weak_loss
from training.texture.samples import WarmupSampler, build_pool

pytestmark = pytest.mark.slow
log = logging.getLogger(__name__)

A100 = Path(__file__).resolve().parents[1] / "configs" / "a100.yaml"
BATCH = 2  # a100.yaml trains at 8 (finetune) and 64 (warmup) per GPU
ASSET = "anny_right"


def peak_rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # kB on Linux


def changed(before: dict[str, torch.Tensor], module: torch.nn.Module) -> set[str]:
    return {
        k for k, v in module.state_dict().items() if k in before and not torch.equal(before[k], v)
    }


@pytest.fixture(scope="module")
def a100():
    config = load_config(A100)
    return {name: parse_stage(config, name) for name in ("base", "warmup", "finetune")}


def test_finetune_step_at_a100_size(a100):
    base, warm, fine = a100["base"], a100["warmup"], a100["finetune"]
    assert base.model.preset == "hamer-h" and fine.variant == "H"
    torch.manual_seed(0)
    t0 = time.perf_counter()
    regressor = Regressor(base.model.preset, ASSET)
    completer = TextureCompleter(warm.model)
    counts = regressor.num_parameters()
    assert counts["backbone"] > 600e6  # ViT-H/16: 1280-d, 32 blocks
    assert 0.9e6 < count_parameters(completer) < 1.2e6  # the paper's ~1.1M completer
    # freezes the backbone and the completer (and keeps them in eval mode), as the stage does
    FinetuneModel(regressor, completer, train_completer=False).train()
    built = time.perf_counter() - t0
    data = DataConfig(count=BATCH, seed=fine.data.seed)  # synthetic, with a100's augmentation
    dataset = build_dataset(data, fine.seed)
    batch = collate([dataset[i] for i in range(BATCH)])
    mesh = MeshTopology(load_asset(ASSET))
    k = crop_intrinsics(256)
    head = [p for p in regressor.parameters() if p.requires_grad]
    assert 0 < sum(p.numel() for p in head) < counts["total"] - counts["backbone"] + 1
    optimizer = torch.optim.AdamW(head, lr=fine.train.lr, weight_decay=fine.train.weight_decay)
    frozen = {k: v.clone() for k, v in regressor.backbone.state_dict().items()}
    trained = {k: v.clone() for k, v in regressor.head.state_dict().items()}
    frozen_completer = {k: v.clone() for k, v in completer.state_dict().items()}

    t1 = time.perf_counter()
    out = regressor(batch["image"])
    assert out.vertices.shape == (BATCH, load_asset(ASSET).num_vertices, 3)
    losses = base_loss(out, batch, fine.loss)
    verts = predicted_camera_vertices(out, fine.texture.camera_grad)
    tc = fine.texture
    add_texture_term(losses, batch["image"], verts, k, completer, mesh, tc, tc.lambda_tex)
    optimizer.zero_grad()
    losses["loss"].backward()
    torch.nn.utils.clip_grad_norm_(head, fine.train.grad_clip)
    optimizer.step()
    step = time.perf_counter() - t1

    assert torch.isfinite(losses["loss"]) and losses["tex"] > 0
    assert not changed(frozen, regressor.backbone)  # frozen, as the paper fine-tunes
    assert not changed(frozen_completer, completer)  # variant H: the completer is frozen
    assert changed(trained, regressor.head)
    log.info(
        "finetune H at a100 size: %s parameters, built in %.1f s, one step of %d crops in "
        "%.1f s (loss %.4f, tex %.4f), peak RSS %.2f GiB",
        counts,
        built,
        BATCH,
        step,
        float(losses["loss"]),
        float(losses["tex"]),
        peak_rss_gib(),
    )


def test_warmup_step_at_a100_size(a100):
    warm = a100["warmup"]
    torch.manual_seed(0)
    completer = TextureCompleter(warm.model).train()
    pool = build_pool(warm.data.train_seed, 2, warm.data.perturb, progress=False)
    batch = WarmupSampler(pool, warm.data.sampling).batch(np.random.default_rng(0), BATCH)
    tc = warm.train
    optimizer = torch.optim.AdamW(completer.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    before = {k: v.clone() for k, v in completer.state_dict().items()}
    t0 = time.perf_counter()
    pred = completer(batch["uv"], batch["rgb"], batch["valid"])
    assert pred.shape == (BATCH, 3, 224, 224)
    losses = weak_loss(pred, batch["target"], batch["mask"], tc.lambda_freq)
    optimizer.zero_grad()
    losses["loss"].backward()
    torch.nn.utils.clip_grad_norm_(completer.parameters(), tc.grad_clip)
    optimizer.step()
    step = time.perf_counter() - t0
    assert torch.isfinite(losses["loss"]) and changed(before, completer)
    log.info(
        "warmup at a100 size: %d parameters, one step of %d sample sets (L = %d) in %.2f s, "
        "peak RSS %.2f GiB",
        count_parameters(completer),
        BATCH,
        batch["uv"].shape[1],
        step,
        peak_rss_gib(),
    )
