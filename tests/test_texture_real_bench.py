"""bench texture-real's scoring (no photos needed: the protocols on a made-up hand)."""

import argparse
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from bench import texture_real as tr
from handtex.runtime.pipeline import Pipeline


def test_summarise_counts_wins_against_the_best_fill():
    names = [*tr.FILLS, "completer", "completer raw"]
    per_hand = []
    for h in range(4):
        row = {m: 20.0 for m in names}
        row["nearest"] = 10.0  # the best fill
        row["completer"] = 9.0 if h < 3 else 11.0  # wins on 3 of 4 hands
        per_hand.append({"a": row})
    out = tr.summarise(per_hand, [tr.Completer("completer", None)])["a"]
    assert out["best_fill"] == "nearest"
    assert out["wins"]["completer"]["share_of_hands_beating_best_fill"] == 0.75
    assert out["wins"]["completer"]["ratio_to_best_fill"] == round(9.5 / 10.0, 3)
    assert out["methods"]["completer"]["std"] == round(float(np.std([9, 9, 9, 11])), 3)
    assert out["best_of_every_fill"] == "nearest"


def test_the_surface_fill_is_reported_beside_the_classical_best_not_instead_of_it():
    # the bar is against its classical fills; the completer's own input, the
    # surface fill, gets a ratio of its own
    names = [*tr.FILLS, "completer", "completer raw"]
    per_hand = [{"a": {m: 20.0 for m in names} | {"nearest": 10.0, "surface": 8.0}}] * 2
    for row in per_hand:
        row["a"]["completer"] = 7.2
    out = tr.summarise(per_hand, [tr.Completer("completer", None)])["a"]
    assert out["best_fill"] == "nearest" and out["best_of_every_fill"] == "surface"
    assert out["wins"]["completer"]["ratio_to_best_fill"] == 0.72
    assert out["wins"]["completer"]["ratio_to_best_of_every_fill"] == 0.9


class _Pipeline:
    """What run_hand uses of the service's Pipeline: its completion, without models."""

    texture_samples = 4000
    keep_observed = True
    _helper = ThreadPoolExecutor(1)
    complete_samples = Pipeline.complete_samples

    def observed_texels(self, uv, rgb):
        from handtex.observed_texture import observed_texture

        return observed_texture(uv, rgb, 224)


def test_run_hand_scores_every_protocol_and_a_perfect_completer_scores_zero():
    size = 224
    rng = np.random.default_rng(0)
    mask = np.zeros((size, size), bool)
    mask[20:200, 20:200] = True
    index = rng.choice(np.flatnonzero(mask), 3000, replace=False)
    truth = np.zeros((size * size, 3), np.float32)
    truth[:] = (0.7, 0.5, 0.4)
    truth[: size * size // 2] = (0.5, 0.35, 0.3)  # two tones: the fills err at the step
    rows, cols = np.divmod(index, size)
    uv = np.stack([(cols + 0.5) / size, 1 - (rows + 0.5) / size], -1).astype(np.float32)
    hand = tr.RealHand("made-up", uv, truth[index], index, None, None, None, None, None)
    oracle = tr.Completer("oracle", lambda u, c: truth.reshape(size, size, 3))
    args = argparse.Namespace(
        grid=6, share=0.35, seeds=2, far=[4.0], densities=[200, 5000], delight=False
    )
    out = tr.run_hand(hand, _Pipeline(), [oracle], mask, args)
    assert set(out) == {"a", "c4", "b200", "b5000"}
    assert out["a"]["oracle raw"] == 0.0
    assert out["a"]["mean_color"] > 5.0
    assert np.isnan(out["b5000"]["nearest"])  # more texels asked than the hand shows
    assert hand.error_maps["oracle"].shape == (size, size, 3)


def test_on_true_hand_looks_each_sample_up_in_the_full_photo():
    from types import SimpleNamespace

    # A 4 x 4 render window at (2, 1) of a photo downscaled by 2: pixel (x, y) of the window
    # is photo pixel ((x + 2 + 0.5) * 2, (y + 1 + 0.5) * 2), rounded down.
    ys, xs = np.nonzero(np.ones((4, 4), bool))
    inside = np.full(16, 5.0)
    inside[0] = 1.0  # within ERODE of the silhouette: not a back-projected sample
    view = SimpleNamespace(foreground=(ys, xs, inside), window=(2, 1, 6, 5), scale=(0.5, 0.5))
    mask = np.zeros((20, 20), bool)
    mask[2 * (1 + 2) + 1, 2 * (2 + 3) + 1] = True  # window pixel (x 3, y 2)
    got = tr.on_true_hand(view, mask)
    assert got.shape == (15,) and got.sum() == 1
    assert got[2 * 4 + 3 - 1]  # row-major, less the dropped first pixel


def test_the_extended_surface_fill_holds_the_given_texels_on_the_layout():
    from handtex.surface_fill import default_surface_graph

    size = 224
    mask = np.zeros(size * size, bool)
    mask[default_surface_graph(size).flat] = True
    rng = np.random.default_rng(1)
    index = rng.choice(np.flatnonzero(mask), 2000, replace=False)
    rgb = rng.uniform(0.3, 0.8, (len(index), 3))
    out = tr.fill("surface_extended", (index, rgb), mask.reshape(size, size))
    assert out.shape == (size, size, 3) and out.dtype == np.float32
    np.testing.assert_allclose(out.reshape(-1, 3)[index], rgb, rtol=1e-6)
    assert np.all(out.reshape(-1, 3)[~mask] == 0.0)
    assert 0.0 <= out.min() and out.max() <= 1.0
    assert np.all(out.reshape(-1, 3)[mask].max(1) > 0.0)  # every texel of the layout filled
