"""Warm-up retraining: the kept-texel loss weight, pools keyed by the renders, `init_from`
(a narrower head starts fresh), distillation from a trained completer."""

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from training.run import main
from training.stages.warmup import TrainConfig, load_completer, load_matching, warmup_losses
from training.texture.completer import CompleterConfig, TextureCompleter
from training.texture.samples import (
    TextureItem,
    build_pool,
    cached_pool,
    collate,
    engine_version,
    texel_uv,
)

SMOKE = Path(__file__).resolve().parents[1] / "configs" / "warmup_smoke.yaml"


def dense_item() -> TextureItem:
    """Every texel of a 40 x 40 block as input, supervised on the whole top half."""
    rows, cols = np.mgrid[20:60, 20:60]
    seen = (rows * 224 + cols).reshape(-1)
    uv = texel_uv(seen, None, 0.0)
    target = np.arange(0, 112 * 224)
    return TextureItem(
        uv,
        np.full((len(uv), 3), 0.5, np.float32),
        target,
        np.full((len(target), 3), 0.5, np.float32),
        "view",
    )


def test_observed_weight_lowers_the_loss_weight_only_where_texels_are_kept():
    item = dense_item()
    plain = collate([item])["mask"][0, 0]
    weighted = collate([item], observed_weight=0.2)["mask"][0, 0]
    assert torch.equal(plain[plain == 0], weighted[plain == 0])  # unsupervised stays 0
    assert weighted[40, 40].item() == pytest.approx(0.2, abs=1e-3)  # inside the seen block
    assert weighted[100, 150].item() == 1.0  # supervised, far from every sample
    assert 0.3 < weighted[19, 40].item() < 0.9  # just outside the block: a blend, as kept


def test_a_pool_from_other_renders_is_rebuilt(tmp_path):
    path = tmp_path / "pool.npz"
    pool = build_pool(seed=3, count=2, progress=False)
    assert pool.engine == engine_version()
    assert engine_version() != engine_version("baseline")
    pool.save(path)
    assert cached_pool(path, 3, 2, progress=False).engine == pool.engine
    pool.engine = "default-older"
    pool.textures[:] = 0  # a marker: a reused pool would still carry it
    pool.save(path)
    again = cached_pool(path, 3, 2, progress=False)
    assert again.engine == engine_version() and again.textures.any()


def test_init_from_starts_a_fresh_run_from_given_weights(tmp_path):
    first = tmp_path / "a"
    assert main(["--config", str(SMOKE), f"run_dir={first}"]) == 0
    trained = first / "warmup" / "completer.pt"
    config = yaml.safe_load(SMOKE.read_text())
    config["warmup"]["init_from"] = ""
    smoke = tmp_path / "smoke.yaml"
    smoke.write_text(yaml.safe_dump(config))
    args = ["--config", str(smoke), "warmup.train.steps=0"]
    assert main([*args, f"run_dir={tmp_path / 'b'}", f"warmup.init_from={trained}"]) == 0
    assert main([*args, f"run_dir={tmp_path / 'c'}"]) == 0
    want = load_completer(trained).state_dict()
    got = load_completer(tmp_path / "b" / "warmup" / "completer.pt").state_dict()
    fresh = load_completer(tmp_path / "c" / "warmup" / "completer.pt").state_dict()
    assert all(torch.equal(want[k], got[k]) for k in want)
    assert not all(torch.equal(want[k], fresh[k]) for k in want)


TINY_RESIDUAL = dict(
    embed_exp=4, layers=2, heads=2, decoder_channels=[16, 16, 8, 8, 8], fill="nearest"
)


def test_a_narrower_head_starts_fresh_and_shares_the_rest():
    torch.manual_seed(0)
    wide = TextureCompleter(CompleterConfig(**TINY_RESIDUAL, head_channels=8, head_coarse=4))
    narrow = TextureCompleter(CompleterConfig(**TINY_RESIDUAL, head_channels=4))
    before = {k: v.clone() for k, v in narrow.state_dict().items()}
    fresh, dropped = load_matching(narrow, wide.state_dict())
    assert fresh and all(k.startswith("head.") for k in fresh)
    assert dropped and all(k.startswith("coarse.") for k in dropped)  # the branch it drops
    got, want = narrow.state_dict(), wide.state_dict()
    assert all(torch.equal(got[k], before[k]) for k in fresh)
    assert all(torch.equal(got[k], want[k]) for k in got if k not in fresh)
    with pytest.raises(ValueError, match="no weight"):  # a file of another design
        load_matching(narrow, {"unknown.weight": torch.zeros(1)})


def test_distillation_adds_the_match_to_the_teacher_and_its_gradient():
    torch.manual_seed(0)
    teacher = TextureCompleter(CompleterConfig(**TINY_RESIDUAL, head_channels=8))
    torch.nn.init.normal_(teacher.head[-1].weight, std=0.1)  # not the plain fill
    student = TextureCompleter(CompleterConfig(**TINY_RESIDUAL, head_channels=4))
    batch = collate([dense_item(), dense_item()], fill=True)
    layout = torch.ones(224, 224, dtype=torch.bool)
    tc = TrainConfig(lambda_distill=2.0)
    plain = warmup_losses(student, batch, tc)
    distilled = warmup_losses(student, batch, tc, teacher, layout)
    assert "distill" not in plain and distilled["distill"] > 0
    assert torch.allclose(distilled["loss"], plain["loss"] + 2.0 * distilled["distill"])
    distilled["loss"].backward()
    assert student.head[-1].weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in teacher.parameters())
    # a student that is its teacher has nothing to learn from it
    same = warmup_losses(teacher, batch, tc, teacher, layout)
    assert same["distill"].item() == pytest.approx(0.0, abs=1e-7)
