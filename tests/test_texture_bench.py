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
)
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
    tiny = TextureCompleter(
        CompleterConfig(embed_exp=4, layers=1, heads=2, decoder_channels=[8, 8, 8, 8, 4])
    ).eval()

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


def test_predicted_cases_keep_only_the_inner_samples_they_drew(pool):
    from bench.texture import predicted_cases
    from bench.texture_predicted import PredictedSamples

    rng = np.random.default_rng(0)
    n = 900
    uv = rng.uniform(0.3, 0.6, (n, 2)).astype(np.float32)
    inner = rng.random(n) < 0.5
    fake = PredictedSamples(
        uv=uv,
        rgb=rng.integers(0, 256, (n, 3)).astype(np.uint8),
        inner=inner,
        offset=np.array([0, 0, n]),
        found=np.array([False, True]),
        pck10=np.ones(2),
        on_hand=np.ones(2),
        shading_l1=np.ones(2),
        seed=11,
        engine=pool.engine,
    )
    (case,) = predicted_cases(pool, fake, 200, np.random.default_rng(1))  # item 0: no mesh
    assert len(case.item.uv) == 200 and len(case.keep_uv) < 200
    drawn = {tuple(p) for p in case.item.uv}
    assert all(tuple(p) in drawn for p in case.keep_uv)
    inner_uv = {tuple(p) for p in uv[inner]}
    assert all(tuple(p) in inner_uv for p in case.keep_uv)
    np.testing.assert_allclose(case.item.texture, pool.textures[1] / 255.0)
    (every,) = predicted_cases(pool, fake, None, None)
    assert len(every.item.uv) == n and len(every.keep_uv) == inner.sum()
