"""Classical fills (handtex.texture_fill) and their torch twins (training.texture.fill)."""

import numpy as np
import pytest
import torch
from scipy.ndimage import distance_transform_edt

from handtex.texture_fill import (
    completer_fill,
    completer_fills,
    navier_stokes,
    nearest_with_distance,
    pull_push,
    texel_means,
)
from training.texture import baselines
from training.texture.fill import colour_stats, splat
from training.texture.fill import pull_push as torch_pull_push

T = 224


def smooth_texture(seed: int = 0) -> np.ndarray:
    y, x = np.mgrid[0:T, 0:T] / T
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.2, 0.8, 3)
    return np.stack([a[0] + 0.2 * x, a[1] + 0.2 * y, a[2] + 0.1 * np.sin(6 * x)], -1)


def test_pull_push_numpy_and_torch_agree():
    rng = np.random.default_rng(1)
    uv = rng.uniform(0, 1, (900, 2)).astype(np.float32) * [0.6, 0.8]
    rgb = rng.uniform(0, 1, (900, 3)).astype(np.float32)
    index, means = texel_means(uv, rgb, T)
    want = pull_push(index, means, np.ones((T, T), bool), empty=0.0)
    s, c = splat(
        torch.from_numpy(uv)[None],
        torch.from_numpy(rgb)[None],
        torch.ones(1, 900, dtype=torch.bool),
        T,
    )
    # torch splats every sample; numpy the texel means: the same colour sums per count only
    # where one sample hits a texel, so compare on per-texel means splatted once
    grid = torch.zeros(1, 3, T * T)
    grid[0, :, index] = torch.from_numpy(means).T
    count = torch.zeros(1, 1, T * T)
    count[0, 0, index] = 1.0
    got, weights = torch_pull_push(grid.view(1, 3, T, T), count.view(1, 1, T, T))
    assert np.abs(got[0].permute(1, 2, 0).numpy() - want).max() < 1e-5
    assert len(weights) == 6 and weights[0].shape == (1, 1, T, T)
    assert torch.allclose(c.sum(), torch.tensor(900.0)) and s.shape == (1, 3, T, T)


def test_pull_push_fills_a_hole_in_a_smooth_texture_better_than_nearest():
    tex = smooth_texture()
    y, x = np.mgrid[0:T, 0:T] / T
    hole = (abs(x - 0.5) < 0.1) & (abs(y - 0.5) < 0.1)
    index = np.flatnonzero(~hole)
    rgb = tex.reshape(-1, 3)[index]
    mask = np.ones((T, T), bool)
    err = {
        f.__name__: np.abs(f(index, rgb, mask) - tex)[hole].mean()
        for f in (pull_push, baselines.nearest, navier_stokes)
    }
    assert err["pull_push"] < err["nearest"]
    assert err["navier_stokes"] < err["nearest"]


def test_navier_stokes_keeps_the_given_texels():
    rng = np.random.default_rng(2)
    index = rng.choice(T * T, 300, replace=False)
    rgb = rng.uniform(0, 1, (300, 3))
    out = navier_stokes(index, rgb, np.ones((T, T), bool))
    assert np.allclose(out.reshape(-1, 3)[index], rgb, atol=1e-6)


@pytest.mark.parametrize("n", [40, 3000])
def test_nearest_with_distance_matches_the_exact_nearest(n):
    rng = np.random.default_rng(n)
    index = np.sort(rng.choice(T * T, n, replace=False))
    rgb = rng.uniform(0, 1, (n, 3)).astype(np.float32)
    got = nearest_with_distance(index, rgb, T)
    hit = np.zeros(T * T, bool)
    hit[index] = True
    exact = distance_transform_edt(~hit.reshape(T, T))
    # OpenCV labels with a 5 x 5 mask: within a texel plus 2% of the distance
    assert (np.abs(got[3] - exact) < 1.0 + 0.02 * exact).all()
    # the colour is that of a given texel at (about) the nearest distance
    assert np.allclose(got[:3].reshape(3, -1).T[index], rgb)
    ref = baselines.nearest(index, rgb, np.ones((T, T), bool))
    agree = (np.abs(got[:3].transpose(1, 2, 0) - ref).max(-1) < 1e-6).mean()
    assert agree > 0.85  # the rest are ties or near-ties between equally close texels


def test_completer_fill_of_nothing_is_grey_and_far():
    out = completer_fill(np.zeros((0, 2)), np.zeros((0, 3)), T)
    assert out.shape == (4, T, T) and np.allclose(out[:3], 0.5) and np.all(out[3] == T)


def test_completer_fills_uses_only_the_valid_samples():
    rng = np.random.default_rng(3)
    uv, rgb = rng.uniform(0, 1, (2, 50, 2)), rng.uniform(0, 1, (2, 50, 3))
    valid = np.ones((2, 50), bool)
    valid[1, 25:] = False
    out = completer_fills(uv, rgb, valid, T)
    assert np.allclose(out[1], completer_fill(uv[1, :25], rgb[1, :25], T))
    assert not np.allclose(out[1], completer_fill(uv[1], rgb[1], T))


def test_colour_stats_ignore_padding_and_floor_the_spread():
    rgb = torch.tensor([[[0.2, 0.4, 0.6], [0.4, 0.6, 0.8], [9.0, 9.0, 9.0]]])
    valid = torch.tensor([[True, True, False]])
    mean, scale = colour_stats(rgb, valid)
    assert torch.allclose(mean, torch.tensor([[0.3, 0.5, 0.7]]))
    assert torch.allclose(scale, torch.tensor([[0.1]]))
    mean, scale = colour_stats(torch.full((1, 2, 3), 0.5), torch.ones(1, 2, dtype=torch.bool))
    assert float(scale) == pytest.approx(0.02)
    mean, scale = colour_stats(torch.zeros(1, 2, 3), torch.zeros(1, 2, dtype=torch.bool))
    assert torch.allclose(mean, torch.full((1, 3), 0.5))
