"""handtex.observed_texture: seen texels kept, unseen ones completed, a soft border between."""

import numpy as np

from handtex.observed_texture import keep_observed, observed_texture, splat_texels
from handtex.uv import texel_centres_uv

T = 32


def test_splat_sums_and_counts_per_texel():
    uv = np.array([[0.5 / T, 1 - 0.5 / T], [0.6 / T, 1 - 0.4 / T], [0.99, 0.01]])
    rgb = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, 0.2, 0.2]])
    colour, count = splat_texels(uv, rgb, T)
    assert count[0, 0] == 2 and count[T - 1, T - 1] == 1 and count.sum() == 3
    np.testing.assert_allclose(colour[0, 0], [1.0, 1.0, 0.0])  # row 0 is v = 1


def test_dense_region_is_kept_far_region_is_completed_border_is_blended():
    centres = texel_centres_uv(T, T).reshape(-1, 2)
    left = centres[:, 0] < 0.5  # the photo saw the left half, at every texel
    truth = np.stack([centres[:, 0], centres[:, 1], np.full(len(centres), 0.3)], -1)
    completed = np.full((T, T, 3), 0.9)
    out = keep_observed(completed, centres[left], truth[left])
    truth = truth.reshape(T, T, 3)
    np.testing.assert_allclose(out[:, 2 : T // 2 - 2], truth[:, 2 : T // 2 - 2], atol=1e-6)
    np.testing.assert_allclose(out[:, T // 2 + 5 :], 0.9)  # nothing seen (4 sigma away)
    # across the border the blue channel goes from the seen 0.3 to the completed 0.9
    blue = out[T // 2, T // 2 - 2 : T // 2 + 3, 2]
    assert np.all(np.diff(blue) >= -1e-9) and 0.3 - 1e-9 <= blue.min() and blue.max() <= 0.9


def test_sparse_samples_weigh_little_and_nothing_seen_changes_nothing():
    completed = np.random.default_rng(0).random((T, T, 3))
    np.testing.assert_array_equal(
        keep_observed(completed, np.zeros((0, 2)), np.zeros((0, 3))), completed
    )
    _, confidence = observed_texture(np.array([[0.5, 0.5]]), np.array([[1.0, 1.0, 1.0]]), T)
    assert confidence.max() < 0.5  # one lone sample does not overrule the completer


def test_uv_mask_keeps_the_completer_outside_the_layout():
    centres = texel_centres_uv(T, T).reshape(-1, 2)
    completed = np.zeros((T, T, 3))
    mask = np.zeros((T, T), bool)
    mask[:, : T // 2] = True
    out = keep_observed(completed, centres, np.ones((len(centres), 3)), mask)
    assert (out[:, : T // 2] == 1).all() and (out[:, T // 2 :] == 0).all()
