"""Rotated hand rects and their crops against hand-computed cases."""

import math

import numpy as np
import pytest

from handtex.camera import apply_affine, invert_affine, warp_crop
from handtex.frontend.roi import (
    ROI_LANDMARKS,
    RotatedRect,
    bbox_to_rect,
    landmarks_to_hand_rect,
    landmarks_to_rect,
    normalize_radians,
    palm_to_hand_rect,
    rect_to_crop_matrix,
    rotate_rect,
    transform_rect,
    upright_rotation,
)

CROP_CORNERS = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)


@pytest.mark.parametrize(
    "end,expected",
    [
        ((0, -1), 0.0),
        ((1, 0), math.pi / 2),
        ((-1, 0), -math.pi / 2),
        ((0, 1), -math.pi),
        ((1, -1), math.pi / 4),
    ],
)
def test_upright_rotation(end, expected):
    # y is down: (0, -1) already points up; fingers to the right need a quarter turn.
    assert upright_rotation((0, 0), end) == pytest.approx(expected)


def test_normalize_radians():
    assert normalize_radians(math.pi) == pytest.approx(-math.pi)
    assert normalize_radians(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert normalize_radians(-math.pi) == pytest.approx(-math.pi)


def test_corners_clockwise_on_screen():
    r = RotatedRect(10, 20, 4, 2, math.pi / 2)
    # A quarter turn clockwise: the top-left corner goes to the top-right of the centre.
    np.testing.assert_allclose(r.corners(), [[11, 18], [11, 22], [9, 22], [9, 18]], atol=1e-12)
    np.testing.assert_allclose(r.bbox(), [9, 18, 11, 22], atol=1e-12)


def test_transform_rect_shifts_along_the_rect():
    r = RotatedRect(100, 100, 20, 40, math.pi / 2)
    t = transform_rect(r, 2.0, 2.0, shift_y=-0.5, square_long=True)
    # Rect "up" is image +x at a quarter turn: shift 0.5 x 40 = 20 pixels to the right.
    assert (t.cx, t.cy) == pytest.approx((120, 100))
    assert (t.width, t.height, t.rotation) == pytest.approx((80, 80, math.pi / 2))
    t0 = transform_rect(RotatedRect(0, 0, 10, 4), shift_x=0.5, shift_y=0.5)
    assert (t0.cx, t0.cy, t0.width, t0.height) == pytest.approx((5, 2, 10, 4))


def test_palm_to_hand_rect_upright_and_sideways():
    box = np.array([90.0, 80.0, 110.0, 100.0])
    kp = np.zeros((7, 2))
    kp[0], kp[2] = (100, 100), (100, 80)  # wrist below the middle MCP: upright
    r = palm_to_hand_rect(box, kp)
    # shift -0.5 x 20 up, square, x 2.6
    assert (r.cx, r.cy, r.width, r.height, r.rotation) == pytest.approx((100, 80, 52, 52, 0))
    kp[0], kp[2] = (90, 90), (110, 90)  # fingers to the right
    r = palm_to_hand_rect(box, kp)
    assert (r.cx, r.cy, r.rotation) == pytest.approx((110, 90, math.pi / 2))


def _upright_hand():
    """21 keypoints: wrist at (0, 10), the PIPs on y = 0, ROI landmarks within x [-2, 2]."""
    k = np.zeros((21, 2))
    k[0] = (0, 10)
    k[[1, 2, 3]] = [(-2, 8), (-2, 6), (-2, 4)]
    k[[5, 9, 13, 17]] = [(-1, 4), (0, 4), (1, 4), (2, 4)]
    k[[6, 10, 14, 18]] = [(-1, 0), (0, 0), (1, 0), (2, 1)]
    k[[4, 7, 8, 11, 12, 15, 16, 19, 20]] = (50, -50)  # not ROI landmarks: ignored
    return k


def test_landmarks_to_rect_upright():
    r = landmarks_to_rect(_upright_hand())
    assert (r.cx, r.cy, r.width, r.height, r.rotation) == pytest.approx((0, 5, 4, 10, 0))
    h = landmarks_to_hand_rect(_upright_hand())
    # shift -0.1 x 10, square to 10, x 2
    assert (h.cx, h.cy, h.width, h.height, h.rotation) == pytest.approx((0, 4, 20, 20, 0))


@pytest.mark.parametrize("angle", [0.3, math.pi / 2, -2.0, 3.0])
def test_landmarks_to_rect_turns_with_the_hand(angle):
    # Turning the hand clockwise by `angle` about (7, 3) turns its rect by the same.
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    pivot = np.array([7.0, 3.0])
    k = (_upright_hand() - pivot) @ rot.T + pivot
    r = landmarks_to_rect(k)
    expected_centre = rot @ (np.array([0.0, 5.0]) - pivot) + pivot
    assert (r.cx, r.cy) == pytest.approx(tuple(expected_centre))
    assert (r.width, r.height) == pytest.approx((4, 10))
    assert r.rotation == pytest.approx(normalize_radians(angle))
    assert set(ROI_LANDMARKS) == {0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18}


def test_bbox_to_rect():
    r = bbox_to_rect([10, 20, 30, 60], scale=1.5, rotation=0.5)
    assert (r.cx, r.cy, r.width, r.height, r.rotation) == (20, 40, 60, 60, 0.5)
    assert rotate_rect(r, math.pi).rotation == pytest.approx(0.5 - math.pi)


def test_crop_matrix_axis_aligned():
    m = rect_to_crop_matrix(RotatedRect(100, 50, 40, 20), 224)
    np.testing.assert_allclose(
        apply_affine(m, np.array([[80.0, 40], [120, 60]])), [[0, 0], [224, 224]]
    )
    mf = rect_to_crop_matrix(RotatedRect(100, 50, 40, 20), 224, flip=True)
    np.testing.assert_allclose(
        apply_affine(mf, np.array([[80.0, 40], [120, 60]])), [[224, 0], [0, 224]]
    )


@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("rotation", [0.0, 0.7, math.pi / 2, -2.5])
def test_crop_matrix_maps_corners_and_inverts(rotation, flip):
    rect = RotatedRect(321.5, 123.25, 80, 60, rotation)
    m = rect_to_crop_matrix(rect, 224, flip)
    expected = CROP_CORNERS * 224
    if flip:
        expected = expected[[1, 0, 3, 2]]
    np.testing.assert_allclose(apply_affine(m, rect.corners()), expected, atol=1e-9)
    pts = np.random.default_rng(0).uniform(0, 224, (10, 2))
    np.testing.assert_allclose(apply_affine(m, apply_affine(invert_affine(m), pts)), pts, atol=1e-9)
    # The rect's "up", (sin r, -cos r) in the image, is the crop's up.
    up = apply_affine(m, rect.centre + 10 * np.array([math.sin(rotation), -math.cos(rotation)]))
    np.testing.assert_allclose(up, [112, 112 - 10 * 224 / 60], atol=1e-9)


def test_crop_shows_a_marked_pixel_where_the_matrix_says():
    image = np.zeros((200, 300, 3), np.uint8)
    image[60:64, 200:204] = 255  # a 4 x 4 dot centred on (202, 62)
    rect = RotatedRect(180, 80, 100, 100, 2.0)
    m = rect_to_crop_matrix(rect, 200, flip=True)
    crop = warp_crop(image, m, 200)
    ys, xs = np.nonzero(crop[..., 0] > 100)
    found = np.array([xs.mean() + 0.5, ys.mean() + 0.5])
    np.testing.assert_allclose(found, apply_affine(m, np.array([202.0, 62.0])), atol=0.5)


def test_a_rects_mirrored_crop_is_its_plain_crop_flipped():
    # The front end flips the plain crop for the second pass's mirrored one instead of warping.
    rng = np.random.default_rng(11)
    for _ in range(40):
        image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
        rect = RotatedRect(*rng.uniform([0, 0, 10, 10, -3.2], [160, 120, 300, 300, 3.2]))
        plain = warp_crop(image, rect_to_crop_matrix(rect, 64), 64)
        np.testing.assert_array_equal(
            warp_crop(image, rect_to_crop_matrix(rect, 64, True), 64), plain[:, ::-1]
        )
