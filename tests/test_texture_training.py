"""Warm-up retraining: the kept-texel loss weight, pools keyed by the renders, `init_from`."""

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from training.run import main
from training.stages.warmup import load_completer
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
