"""Crop and camera conventions: round trips, HaMeR's formulas, numpy/torch agreement."""

import numpy as np
import pytest
import torch

from handtex.camera import (
    CROP_SIZE,
    FOCAL_LENGTH,
    _whole_blocks,
    affine_det,
    apply_affine,
    backbone_columns,
    bbox_to_crop,
    cam_crop_to_full,
    crop_matrix,
    full_image_focal,
    invert_affine,
    perspective_projection,
    warp_crop,
    weak_perspective_to_translation,
)


def test_bbox_to_crop_is_square_around_centre():
    centre, side = bbox_to_crop(np.array([10.0, 20.0, 50.0, 100.0]))
    np.testing.assert_allclose(centre, [30.0, 60.0])
    assert side == pytest.approx(160.0)  # 2.0 x the longer side (80)


@pytest.mark.parametrize("flip", [False, True])
def test_point_to_crop_and_back(flip):
    rng = np.random.default_rng(0)
    m = crop_matrix(np.array([321.3, 207.9]), 143.0, flip=flip)
    pts = rng.uniform(0, 640, size=(50, 2))
    back = apply_affine(invert_affine(m), apply_affine(m, pts))
    np.testing.assert_allclose(back, pts, atol=1e-9)
    # The crop square's corners land on the crop's corners.
    corners = apply_affine(
        m, np.array([[321.3 - 71.5, 207.9 - 71.5], [321.3 + 71.5, 207.9 + 71.5]])
    )
    expected = [[0, 0], [CROP_SIZE, CROP_SIZE]] if not flip else [[CROP_SIZE, 0], [0, CROP_SIZE]]
    np.testing.assert_allclose(corners, expected, atol=1e-9)


def test_closed_form_affine_inverse_and_determinant_are_lapacks():
    # One map and a stack of them, mirrored ones included (negative determinants).
    rng = np.random.default_rng(3)
    stack = rng.normal(size=(4, 5, 2, 3)) * [[[[300.0, 20.0, 500.0]]]]
    for m in (stack, stack[0, 0]):
        linear = np.linalg.inv(m[..., :2])
        shift = -np.einsum("...ij,...j->...i", linear, m[..., 2])
        expected = np.concatenate([linear, shift[..., None]], axis=-1)
        np.testing.assert_allclose(invert_affine(m), expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(affine_det(m), np.linalg.det(m[..., :2]), rtol=1e-12)
    assert not np.isfinite(invert_affine(np.zeros((2, 3)))).all()  # singular: no silent zeros


def test_warp_crop_writes_into_out_when_given():
    # The front end warps each crop straight into its batch.
    rng = np.random.default_rng(7)
    image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    m = crop_matrix(np.array([80.3, 61.2]), 90.0)
    want = warp_crop(image, m, 64)
    batch = np.zeros((2, 64, 64, 3), np.uint8)
    assert np.shares_memory(warp_crop(image, m, 64, out=batch[1]), batch)
    np.testing.assert_array_equal(batch[1], want)
    assert not batch[0].any()
    strided = np.zeros((64, 128, 3), np.uint8)[:, ::2]  # not contiguous: OpenCV copies back
    np.testing.assert_array_equal(warp_crop(image, m, 64, out=strided), want)
    np.testing.assert_array_equal(strided, want)


def test_warp_crop_moves_a_pixel_where_the_matrix_says():
    image = np.zeros((300, 400, 3), np.uint8)
    image[150:152, 100:102] = 255  # a 2x2 dot centred on pixel corner (101, 151)
    m = crop_matrix(np.array([101.0, 151.0]), 64.0)  # 4x magnification, dot at the crop centre
    crop = warp_crop(image, m)
    ys, xs = np.nonzero(crop[..., 0] > 127)
    assert abs(xs.mean() + 0.5 - CROP_SIZE / 2) < 0.75
    assert abs(ys.mean() + 0.5 - CROP_SIZE / 2) < 0.75


def test_warp_crop_matches_a_bilinear_reference_and_antialiases_big_reductions():
    """Against a direct bilinear reference (pixel centres at +0.5, black outside), and a
    fine checkerboard shrunk 8x comes out as its mean grey, not as aliasing stripes."""
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    m = np.array([[1.3, 0.4, -5.0], [-0.3, 1.1, 7.0]])  # rotation, scale and shift
    crop = warp_crop(image, m, 48).astype(float)
    inv = invert_affine(m)
    ys, xs = np.mgrid[0:48, 0:48] + 0.5
    src = np.stack([xs, ys], -1) @ inv[:, :2].T + inv[:, 2] - 0.5  # integer-centred source
    x0, y0 = np.floor(src[..., 0]).astype(int), np.floor(src[..., 1]).astype(int)
    fx, fy = (src[..., 0] - x0)[..., None], (src[..., 1] - y0)[..., None]
    padded = np.pad(image.astype(float), ((1, 2), (1, 2), (0, 0)))

    def at(y, x):
        return padded[np.clip(y + 1, 0, 62), np.clip(x + 1, 0, 82)]

    ref = (1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1)) + fy * (
        (1 - fx) * at(y0 + 1, x0) + fx * at(y0 + 1, x0 + 1)
    )
    inside = (src[..., 0] > 0) & (src[..., 0] < 79) & (src[..., 1] > 0) & (src[..., 1] < 59)
    assert np.abs(crop - ref)[inside].max() <= 1.0  # OpenCV's fixed-point weights
    checker = ((np.indices((800, 800)).sum(0) % 2) * 255).astype(np.uint8)
    small = warp_crop(checker, crop_matrix(np.array([400.0, 400.0]), 800.0, 100), 100)
    assert abs(small.astype(float).mean() - 127.5) < 2 and small.std() < 3


@pytest.mark.parametrize("size", [(601, 803), (480, 640), (97, 131)])
def test_big_reductions_fill_the_crop_with_the_photo(size):
    """The prefilter's integer box factor: a photo whose sides are not multiples of it still
    fills its crop, bright up to its border (the bilinear step blends the last pixel)."""
    h, w = size
    image = np.full((h, w, 3), 200, np.uint8)
    crop = warp_crop(image, crop_matrix(np.array([w / 2, h / 2]), 1.02 * max(w, h), 64), 64)
    rows = np.flatnonzero(crop[:, 32, 0] > 100)
    cols = np.flatnonzero(crop[32, :, 0] > 100)
    assert np.abs(crop[rows[1] : rows[-1], cols[1] : cols[-1]].astype(int) - 200).max() <= 1
    assert cols[-1] - cols[0] >= 61 * w / max(w, h)  # the whole width: no column dropped


def test_whole_blocks_widen_the_region_inside_the_photo():
    assert _whole_blocks(0, 641, 2, 641) == (0, 640)  # no room: narrowed to a multiple
    assert _whole_blocks(3, 10, 4, 11) == (3, 11)  # grown at the far side first
    assert _whole_blocks(3, 10, 4, 10) == (2, 10)  # then at the near side
    lo, hi = _whole_blocks(5, 12, 3, 100)
    assert (hi - lo) % 3 == 0 and lo <= 5 and hi >= 12
    assert _whole_blocks(0, 3, 4, 3) == (0, 0)  # smaller than one block


def test_backbone_columns_is_hamers_slice():
    assert backbone_columns() == slice(32, 224)


def test_weak_perspective_translation_projects_with_scale_s():
    """A unit offset at depth tz projects to s * crop/2 pixels: s is scale in [-1, 1] units."""
    cam = np.array([0.8, 0.01, -0.02])
    t = weak_perspective_to_translation(cam)
    assert t[2] == pytest.approx(2 * FOCAL_LENGTH / (CROP_SIZE * 0.8))
    pts = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0]]) + t
    uv = perspective_projection(pts, FOCAL_LENGTH, [CROP_SIZE / 2, CROP_SIZE / 2])
    assert uv[1, 0] - uv[0, 0] == pytest.approx(0.001 * 0.8 * CROP_SIZE / 2, rel=1e-6)


def test_cam_crop_to_full_matches_the_crop_projection():
    """A point projected in the crop camera, mapped to the full image, lands where the
    full-image camera from cam_crop_to_full projects it."""
    rng = np.random.default_rng(1)
    image_size = np.array([640.0, 480.0])
    centre, side = np.array([400.0, 150.0]), 180.0
    cam = np.array([0.7, 0.02, -0.05])
    points = rng.normal(scale=0.05, size=(20, 3))
    crop_px = perspective_projection(
        points + weak_perspective_to_translation(cam), FOCAL_LENGTH, [CROP_SIZE / 2] * 2
    )
    full_from_crop = apply_affine(invert_affine(crop_matrix(centre, side)), crop_px)
    t_full = cam_crop_to_full(cam, centre, np.asarray(side), image_size)
    full_px = perspective_projection(points + t_full, full_image_focal(image_size), image_size / 2)
    # Weak perspective: equal up to the depth variation of the points (small at ~10 m depth
    # for a 5000 px focal), so compare with a tolerance relative to the crop scale.
    np.testing.assert_allclose(full_px, full_from_crop, atol=0.05 * side / CROP_SIZE * 10)


def test_cam_crop_to_full_torch_matches_numpy_and_has_gradients():
    cam = np.array([[0.7, 0.02, -0.05], [1.1, -0.1, 0.2]])
    centre = np.array([[400.0, 150.0], [50.0, 60.0]])
    side = np.array([180.0, 90.0])
    size = np.array([[640.0, 480.0], [128.0, 256.0]])
    ref = cam_crop_to_full(cam, centre, side, size)
    cam_t = torch.tensor(cam, requires_grad=True)
    out = cam_crop_to_full(cam_t, torch.tensor(centre), torch.tensor(side), torch.tensor(size))
    np.testing.assert_allclose(out.detach().numpy(), ref, rtol=1e-12)
    out.sum().backward()
    assert torch.isfinite(cam_t.grad).all() and cam_t.grad.abs().sum() > 0
