"""SSD anchors of the palm detector against hand-computed values."""

import math

import numpy as np
import pytest

from handtex.frontend.anchors import (
    PALM_ANCHOR_OPTIONS,
    PALM_NUM_ANCHORS,
    SsdAnchorOptions,
    anchor_scale,
    ssd_anchors,
)


def test_palm_anchor_count_and_dtype():
    a = ssd_anchors()
    assert a.shape == (PALM_NUM_ANCHORS, 4) == (2016, 4)
    assert a.dtype == np.float32
    np.testing.assert_array_equal(a[:, 2:], 1.0)  # fixed_anchor_size


def test_first_and_last_anchors():
    a = ssd_anchors()
    # Stride 8 -> 24 x 24 cells, 2 anchors per cell (aspect 1 + the interpolated one).
    np.testing.assert_allclose(a[0, :2], [0.5 / 24, 0.5 / 24])
    np.testing.assert_allclose(a[1, :2], [0.5 / 24, 0.5 / 24])
    np.testing.assert_allclose(a[2, :2], [1.5 / 24, 0.5 / 24])  # next column, same row
    np.testing.assert_allclose(a[48, :2], [0.5 / 24, 1.5 / 24])  # next row
    np.testing.assert_allclose(a[1151, :2], [23.5 / 24, 23.5 / 24])
    # Three stride-16 layers merged -> 12 x 12 cells, 6 anchors per cell.
    np.testing.assert_allclose(a[1152:1158, :2], [[0.5 / 12, 0.5 / 12]] * 6)
    np.testing.assert_allclose(a[1158, :2], [1.5 / 12, 0.5 / 12])
    np.testing.assert_allclose(a[-1, :2], [11.5 / 12, 11.5 / 12])


@pytest.mark.parametrize(
    "block,cells,per_cell", [(slice(0, 1152), 24, 2), (slice(1152, None), 12, 6)]
)
def test_per_layer_strides(block, cells, per_cell):
    a = ssd_anchors()[block]
    xs = np.unique(a[:, 0])
    assert len(xs) == cells and len(a) == cells * cells * per_cell
    np.testing.assert_allclose(np.diff(xs), 1.0 / cells, atol=1e-6)  # stride / 192


def test_scales_without_fixed_size():
    assert anchor_scale(0.1484375, 0.75, 0, 4) == pytest.approx(0.1484375)
    assert anchor_scale(0.1484375, 0.75, 3, 4) == pytest.approx(0.75)
    assert anchor_scale(0.2, 0.6, 0, 1) == pytest.approx(0.4)
    opts = SsdAnchorOptions(
        input_size_width=16,
        input_size_height=16,
        min_scale=0.2,
        max_scale=0.6,
        strides=(8, 16),
        aspect_ratios=(1.0, 4.0),
    )
    a = ssd_anchors(opts)
    # Layer 0: 2 x 2 cells x (ratio 1, ratio 4, interpolated) ; layer 1: 1 cell x 3.
    assert a.shape == (2 * 2 * 3 + 3, 4)
    s0, s1 = 0.2, 0.6
    np.testing.assert_allclose(a[0], [0.25, 0.25, s0, s0], rtol=1e-6)
    np.testing.assert_allclose(a[1], [0.25, 0.25, s0 * 2, s0 / 2], rtol=1e-6)  # sqrt(4) = 2
    np.testing.assert_allclose(a[2, 2:], [math.sqrt(s0 * s1)] * 2, rtol=1e-6)
    np.testing.assert_allclose(a[-1], [0.5, 0.5, math.sqrt(s1 * 1.0), math.sqrt(s1)], rtol=1e-6)


def test_palm_options_are_mediapipes():
    o = PALM_ANCHOR_OPTIONS
    assert (o.input_size_width, o.input_size_height, o.strides) == (192, 192, (8, 16, 16, 16))
    assert (o.min_scale, o.max_scale, o.fixed_anchor_size) == (0.1484375, 0.75, True)
