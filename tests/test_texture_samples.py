"""Warm-up sample sets: UV <-> texel conventions, visibility, sources, collation, baselines."""

import numpy as np
import pytest
import torch

from training.texture import baselines
from training.texture.samples import (
    SampleConfig,
    WarmupSampler,
    build_pool,
    collate,
    holdout_cells,
    scatter_mean,
    texel_uv,
    uv_to_index,
    view_item,
)


@pytest.fixture(scope="module")
def pool():
    return build_pool(seed=5, count=3, progress=False)


def test_texel_uv_round_trips_through_uv_to_index():
    index = np.array([0, 223, 224, 224 * 224 - 1, 1234])
    assert (uv_to_index(texel_uv(index, None, 0.0)) == index).all()
    jittered = texel_uv(index, np.random.default_rng(0), 0.5)
    assert (uv_to_index(jittered) == index).all()  # jitter stays inside the texel
    # row 0 is the top of the texture: v near 1
    assert texel_uv(np.array([0]), None, 0.0)[0, 1] == pytest.approx(1 - 0.5 / 224)


def test_scatter_mean_averages_shared_texels():
    index, rgb = scatter_mean(np.array([5, 5, 2]), np.array([[0, 0, 0], [1, 1, 1], [0.5] * 3]))
    assert index.tolist() == [2, 5]
    np.testing.assert_allclose(rgb, [[0.5] * 3, [0.5] * 3])


def test_pool_views_see_part_of_the_texture(pool):
    assert pool.textures.shape == (3, 224, 224, 3) and pool.textures.dtype == np.uint8
    seen = pool.visible.sum((1, 2)) / pool.mask.sum()
    assert ((seen > 0.1) & (seen < 0.8)).all()  # one side of the hand, roughly
    assert not (pool.visible & ~pool.mask).any()
    for i in range(3):
        uv, rgb = pool.back_projected(i)
        assert len(uv) > 100 and rgb.min() >= 0 and rgb.max() <= 1


def test_sampler_is_deterministic_and_labels_sources(pool):
    sampler = WarmupSampler(pool, SampleConfig(min_samples=20, max_samples=200))
    a = sampler.batch(np.random.default_rng([0, 3]), 6)
    b = sampler.batch(np.random.default_rng([0, 3]), 6)
    for k in a:
        assert torch.equal(a[k], b[k])
    sources = {sampler.draw(np.random.default_rng(i), 50).source for i in range(40)}
    assert sources == {"view", "random", "perturbed_gt"}


def test_collate_pads_and_builds_the_sparse_map(pool):
    sampler = WarmupSampler(pool, SampleConfig(min_samples=20, max_samples=200))
    rng = np.random.default_rng(1)
    items = [sampler.draw(rng, 30), sampler.draw(rng, 80)]
    b = collate(items)
    length = max(len(it.uv) for it in items)
    assert b["uv"].shape == (2, length, 2) and b["valid"].shape == (2, length)
    assert b["valid"].sum(1).tolist() == [len(it.uv) for it in items]
    assert (b["rgb"][~b["valid"]] == 0).all()
    assert b["target"].shape == (2, 3, 224, 224) and b["mask"].shape == (2, 1, 224, 224)
    assert b["mask"][0].sum().item() == len(items[0].target_index)
    r, c = divmod(int(items[0].target_index[0]), 224)
    torch.testing.assert_close(b["target"][0, :, r, c], torch.from_numpy(items[0].target_rgb[0]))


def test_view_item_samples_visible_texels_of_its_own_texture(pool):
    it = view_item(pool, 0, 500, np.random.default_rng(0))
    assert len(it.uv) == 500 and it.texture.shape == (224, 224, 3)
    assert pool.visible[0].reshape(-1)[it.target_index].all()
    np.testing.assert_allclose(it.rgb, it.texture.reshape(-1, 3)[it.target_index])
    every = view_item(pool, 0, None, None)
    assert len(every.uv) == pool.visible[0].sum()


def test_baselines_fill_the_mask(pool):
    mask = pool.mask
    it = view_item(pool, 1, 300, np.random.default_rng(0))
    for name in ("mean_color", "nearest", "inpaint"):
        pytest.importorskip("cv2") if name == "inpaint" else None
        out = getattr(baselines, name)(it.target_index, it.rgb, mask)
        assert out.shape == (224, 224, 3) and (out[~mask] == 0).all()
        if name != "mean_color":  # samples are kept exactly
            np.testing.assert_allclose(out.reshape(-1, 3)[it.target_index], it.rgb, atol=1e-6)
    mean = baselines.mean_texture(pool.textures, mask)
    np.testing.assert_allclose(
        mean[mask], pool.textures.astype(float).mean(0)[mask] / 255, atol=1e-5
    )


def test_holdout_cells_hide_whole_cells_in_the_asked_share():
    rng = np.random.default_rng(0)
    index = np.flatnonzero(rng.random(224 * 224) < 0.3)
    held = holdout_cells(index, 6, 0.35, np.random.default_rng(1))
    rows, cols = np.divmod(index, 224)
    cell = (rows * 6 // 224) * 6 + cols * 6 // 224
    held_cells = set(cell[held].tolist())
    assert held_cells.isdisjoint(cell[~held].tolist())  # a cell is hidden whole or not at all
    assert len(held_cells) == round(0.35 * 36)
    again = holdout_cells(index, 6, 0.35, np.random.default_rng(1))
    assert (held == again).all()


def test_cell_holdout_keeps_the_hidden_texels_in_the_target(pool):
    cfg = SampleConfig(mix=[0, 0, 1], min_samples=5000, max_samples=5000, cell_holdout=1.0)
    sampler = WarmupSampler(pool, cfg, fill=True)
    item = sampler.draw(np.random.default_rng(4), 5000)
    given = set(uv_to_index(item.uv).tolist())
    hidden = set(item.target_index.tolist()) - given
    assert len(hidden) > 0.1 * len(item.target_index)  # whole cells are missing from the input
    b = sampler.batch(np.random.default_rng(5), 2)
    assert b["fill"].shape == (2, 4, 224, 224)
