"""`bench texture`'s scoring: regions, kept texels on every method, the margins' signs."""

import numpy as np
import pytest
import torch

from bench.texture import (
    BASELINES,
    METHODS,
    RAW,
    density_rows,
    gt_cases,
    margins,
    region_scores,
)  # fmt: skip
from handtex.metrics import l1_255, ssim
from training.texture.baselines import mean_texture
from training.texture.completer import CompleterConfig, TextureCompleter
from training.texture.samples import build_pool


@pytest.fixture(scope="module")
def pool():
    return build_pool(seed=11, count=2, progress=False)


def test_region_scores_all_is_the_metrics_definition_and_regions_split_it():
    rng = np.random.default_rng(0)
    pred, target = rng.random((32, 32, 3)), rng.random((32, 32, 3))
    mask = np.zeros((32, 32), bool)
    mask[4:28, 2:30] = True
    seen = rng.random((32, 32)) < 0.3
    s = region_scores(pred, target, mask, seen)
    assert s["l1_all"] == pytest.approx(l1_255(pred, target, mask))
    assert s["ssim_all"] == pytest.approx(ssim(pred, target, mask))
    n_seen, n_unseen = (seen & mask).sum(), (mask & ~seen).sum()
    weighted = (s["l1_seen"] * n_seen + s["l1_unseen"] * n_unseen) / (n_seen + n_unseen)
    assert weighted == pytest.approx(s["l1_all"])
    exact = region_scores(target, target, mask, seen)
    assert exact["l1_seen"] == 0 and exact["ssim_unseen"] == pytest.approx(1.0)


def test_every_method_keeps_the_observed_texels(pool):
    torch.manual_seed(0)
    tiny = TextureCompleter(CompleterConfig(embed_exp=4, layers=1, heads=2,
                                            decoder_channels=[8, 8, 8, 8, 4])).eval()  # fmt: skip

    class Args:
        heldout_seed = 11

    rows, counts = density_rows(Args, tiny, pool, mean_texture(pool.textures, pool.mask))
    by = {(r["visible"], r["method"]): r for r in rows}
    assert {r["method"] for r in rows} == {*METHODS, RAW}
    assert counts["gt_texels/all"] == pytest.approx(
        np.mean([c.item.uv.shape[0] for c in gt_cases(pool, None, None)])
    )
    # With every visible texel, the seen ones are the ground truth's for every method, the
    # untrained network's own output is not.
    for m in METHODS:
        assert by[("all", m)]["l1_seen"] < 1.0
    assert by[("all", RAW)]["l1_seen"] > 5.0
    # nearest copies the samples: at 200 of them its seen texels are exact already
    assert by[(200, "nearest")]["l1_seen"] < 1e-3  # float32 blending
    marg = margins(rows)
    assert len(marg) == len(BASELINES) * 5
    one = next(m for m in marg if m["visible"] == 500 and m["baseline"] == "mean_color")
    assert one["l1_all"] == pytest.approx(
        by[(500, "mean_color")]["l1"] - by[(500, "completer")]["l1"]
    )
