"""The completer's transformer reads the samples merged per texel (handtex.completer_inputs
.merge_samples, Models.token_side), its fills every sample."""

import dataclasses

import numpy as np
import pytest

from handtex.completer_inputs import merge_samples, token_feed
from handtex.uv import uv_to_index


def test_samples_are_merged_to_their_texels_means():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0.1, 0.9, (1, 500, 2))
    rgb = rng.uniform(0.0, 1.0, (1, 500, 3))
    valid = np.ones((1, 500), bool)
    valid[0, 400:] = False  # padding is ignored
    muv, mrgb, keep = merge_samples(uv, rgb, valid, side=8)
    flat = uv_to_index(uv[0, :400], 8)
    texels = np.unique(flat)
    assert keep.all() and muv.shape == (1, len(texels), 2) and mrgb.shape == (1, len(texels), 3)
    for i, t in enumerate(texels):  # sorted by texel, each the mean of its own samples
        np.testing.assert_allclose(muv[0, i], uv[0, :400][flat == t].mean(0))
        np.testing.assert_allclose(mrgb[0, i], rgb[0, :400][flat == t].mean(0))
    # every merged uv falls in its own texel: the tokens keep their places
    assert np.array_equal(uv_to_index(muv[0], 8), texels)


def test_rows_are_padded_to_the_fullest_and_an_empty_row_keeps_one_padding_token():
    uv = np.array([[[0.1, 0.1], [0.9, 0.9], [0.12, 0.11]], [[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]])
    rgb = np.arange(18, dtype=float).reshape(2, 3, 3) / 18
    muv, mrgb, keep = merge_samples(uv, rgb, np.ones((2, 3), bool), side=4)
    assert keep.tolist() == [[True, True], [True, False]]
    np.testing.assert_allclose(mrgb[1, 0], rgb[1].mean(0))
    _, _, none = merge_samples(uv[:1], rgb[:1], np.zeros((1, 3), bool), side=4)
    assert none.shape == (1, 1) and not none.any()  # the graph takes L >= 1: the null token


def test_the_token_feed_merges_only_at_a_side():
    rng = np.random.default_rng(1)
    uv, rgb = rng.uniform(0.3, 0.6, (1, 900, 2)), rng.uniform(0, 1, (1, 900, 3))
    valid = np.ones((1, 900), bool)
    raw = token_feed(uv, rgb, valid, 0)
    merged = token_feed(uv, rgb, valid, 112)
    assert raw["uv"].shape == (1, 900, 2)
    assert merged["uv"].shape[1] == len(np.unique(uv_to_index(uv[0], 112))) < 900
    assert merged["uv"].dtype == np.float32 and merged["valid"].dtype == np.bool_


@pytest.fixture(scope="module")
def committed():
    pytest.importorskip("onnxruntime")
    from handtex.runtime.models import load_models

    return load_models("models", 1)


def test_the_service_feeds_tokens_to_the_graph_and_every_sample_to_the_fills(committed):
    rng = np.random.default_rng(2)
    uv, rgb = rng.uniform(0.3, 0.6, (1, 1500, 2)), rng.uniform(0.3, 0.7, (1, 1500, 3))
    valid = np.ones((1, 1500), bool)
    feed = committed.completer_inputs(uv, rgb, valid)
    assert feed["uv"].shape[1] < 1500  # merged
    fills = committed.completer_fills(uv, rgb, valid)
    for name, fill in fills.items():
        np.testing.assert_array_equal(feed[name], fill)  # from the samples, not the tokens
    raw = dataclasses.replace(committed, token_side=0)
    assert raw.completer_inputs(uv, rgb, valid)["uv"].shape[1] == 1500
    merged, whole = committed.complete(uv, rgb, valid), raw.complete(uv, rgb, valid)
    assert merged.shape == whole.shape == (1, 3, 224, 224)
    assert 0 < np.abs(merged - whole).mean() < 0.05  # another feed, about the same texture
