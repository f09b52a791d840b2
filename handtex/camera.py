"""Crop and camera maths, HaMeR's conventions, for numpy arrays and torch tensors alike.

- Image pixels: x right, y down, origin at the top-left corner, pixel centres at +0.5.
- Camera: OpenCV frame (x right, y down, z forward), metres, pinhole.
- Crop: a square of side `rescale * max(w, h)` centred on the hand box, warped to
  CROP_SIZE x CROP_SIZE; the backbone sees its central BACKBONE_WIDTH columns.
- The regressor's weak-perspective camera (s, tx, ty) lives in crop space with
  focal length FOCAL_LENGTH at CROP_SIZE pixels: translation = (tx, ty, 2 f / (CROP_SIZE s)).
- Full image: HaMeR's demo focal, FOCAL_LENGTH / CROP_SIZE * max(W, H), principal
  point at the image centre; `cam_crop_to_full` carries a crop camera there.

Every function takes numpy or torch (see `handtex.array_api`) and keeps it.
"""

from __future__ import annotations

import math

import numpy as np

from handtex.array_api import asarray_like, namespace

CROP_SIZE = 256
BACKBONE_WIDTH = 192  # ViT input is the 256 x 192 centre of the crop
FOCAL_LENGTH = 5000.0  # crop-space focal length at CROP_SIZE pixels
BBOX_RESCALE = 2.0
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def backbone_columns(crop_size: int = CROP_SIZE, width: int = BACKBONE_WIDTH) -> slice:
    """Columns of the crop the backbone sees (HaMeR's `x[:, :, :, 32:-32]`, named)."""
    margin = (crop_size - width) // 2
    return slice(margin, crop_size - margin)


def bbox_to_crop(bbox, rescale: float = BBOX_RESCALE):
    """Hand box (..., 4) as x1, y1, x2, y2 pixels -> crop centre (..., 2) and side (...)."""
    xp = namespace(bbox)
    centre = (bbox[..., :2] + bbox[..., 2:]) / 2.0
    wh = bbox[..., 2:] - bbox[..., :2]
    side = rescale * xp.maximum(wh[..., 0], wh[..., 1])
    return centre, side


def crop_matrix(centre, side, crop_size: int = CROP_SIZE, flip: bool = False) -> np.ndarray:
    """Affine (2, 3) mapping full-image pixels to crop pixels (numpy, one box).

    The crop square [c - side/2, c + side/2] maps onto [0, crop_size] in both axes
    (corners to corners, so pixel centres stay at +0.5). `flip` mirrors the crop
    horizontally (left hands are mirrored into right hands).
    """
    cx, cy = (float(v) for v in np.asarray(centre).reshape(2))
    k = crop_size / float(side)
    m = np.array([[k, 0.0, crop_size / 2 - k * cx], [0.0, k, crop_size / 2 - k * cy]])
    if flip:
        m[0] = [-k, 0.0, crop_size / 2 + k * cx]
    return m


def affine_det(m: np.ndarray) -> np.ndarray | float:
    """Determinant of the linear part of a (2, 3) or (2, 2) map, or of each of a stack
    (..., 2, 3|2): in closed form (numpy's LAPACK call costs 20-40 us per stack here, and
    a request's front end makes a dozen)."""
    m = np.asarray(m, np.float64)
    return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]


def invert_affine(m: np.ndarray) -> np.ndarray:
    """Inverse of a (2, 3) affine, or of each of a stack (..., 2, 3), in closed form (the
    adjugate over the determinant; `affine_det`). Singular maps give infinities or NaNs."""
    m = np.asarray(m, np.float64)
    (a, b, tx), (c, d, ty) = np.moveaxis(m, (-2, -1), (0, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = 1.0 / affine_det(m)
    out = np.empty(m.shape)
    out[..., 0, 0], out[..., 0, 1] = d * inv_det, -b * inv_det
    out[..., 1, 0], out[..., 1, 1] = -c * inv_det, a * inv_det
    out[..., 0, 2] = -(out[..., 0, 0] * tx + out[..., 0, 1] * ty)
    out[..., 1, 2] = -(out[..., 1, 0] * tx + out[..., 1, 1] * ty)
    return out


def apply_affine(m, points):
    """Affine (2, 3) applied to points (..., 2)."""
    m = asarray_like(m, points)
    return points @ m[:, :2].T + m[:, 2]


def weak_perspective_to_translation(
    cam, focal_length: float = FOCAL_LENGTH, crop_size: int = CROP_SIZE
):
    """Weak-perspective (..., 3) = (s, tx, ty) -> camera translation (..., 3) in crop space.

    A mesh at depth tz = 2 f / (crop_size s) projects with scale s * crop_size / 2 per
    metre, i.e. s is the mesh scale in normalised crop units [-1, 1].
    """
    xp = namespace(cam)
    tz = 2.0 * focal_length / (crop_size * cam[..., 0] + 1e-9)
    return xp.stack([cam[..., 1], cam[..., 2], tz], axis=-1)


def full_image_focal(image_size, focal_length: float = FOCAL_LENGTH, crop_size: int = CROP_SIZE):
    """HaMeR's focal length for a full image of size (..., 2) = (W, H): f / crop * max(W, H)."""
    xp = namespace(image_size)
    return focal_length / crop_size * xp.maximum(image_size[..., 0], image_size[..., 1])


def cam_crop_to_full(cam_crop, centre, side, image_size, focal_length=None):
    """Crop camera (..., 3) = (s, tx, ty) -> translation (..., 3) for the full image.

    The full-image camera has principal point at the image centre and focal
    `focal_length` (default `full_image_focal(image_size)`).

    Args:
        cam_crop: (..., 3) weak-perspective camera predicted on the crop.
        centre: (..., 2) crop centre in full-image pixels; side: (...) crop side in pixels.
        image_size: (..., 2) as (W, H).
    """
    xp = namespace(cam_crop)
    if focal_length is None:
        focal_length = full_image_focal(image_size)
    bs = side * cam_crop[..., 0] + 1e-9
    tz = 2.0 * focal_length / bs
    tx = 2.0 * (centre[..., 0] - image_size[..., 0] / 2.0) / bs + cam_crop[..., 1]
    ty = 2.0 * (centre[..., 1] - image_size[..., 1] / 2.0) / bs + cam_crop[..., 2]
    return xp.stack([tx, ty, tz], axis=-1)


def perspective_projection(points, focal_length, principal_point):
    """Pinhole projection of camera-frame points (OpenCV frame, z forward).

    Args:
        points: (..., N, 3) camera-frame points, metres.
        focal_length: scalar or (...) pixels; principal_point: (2,) or (..., 2) pixels.
    Returns:
        (..., N, 2) pixel coordinates.
    """
    f = asarray_like(focal_length, points)
    c = asarray_like(principal_point, points)
    return points[..., :2] / points[..., 2:3] * f[..., None, None] + c[..., None, :]


ANTIALIAS_BELOW = 0.5  # crop pixels per image pixel under which the source is area-averaged


def warp_crop(
    image: np.ndarray, matrix: np.ndarray, crop_size: int = CROP_SIZE, out: np.ndarray | None = None
) -> np.ndarray:
    """Warp an (H, W[, C]) image with a (2, 3) image->crop affine into (crop, crop[, C]),
    written into `out` when given (e.g. one item of a batch: no stacking copy after).

    Bilinear (OpenCV's `warpAffine`); outside the image is black, as in HaMeR's crops. OpenCV
    puts pixel centres at integer coordinates, handtex at +0.5: the matrix is conjugated by
    that half-pixel shift here, once. When the crop shrinks the photo more than 2x (a palm
    detector's 192 px view of a 12 MP photo), bilinear sampling would skip pixels and alias,
    so the source region is first area-averaged (`INTER_AREA`) down to 2 image pixels per
    crop pixel; only the region the crop sees is touched, so a large photo costs what its
    crop costs.
    """
    import cv2

    image = np.asarray(image)
    m = np.asarray(matrix, np.float64)
    scale = math.sqrt(abs(affine_det(m)))
    if 0.0 < scale < ANTIALIAS_BELOW:
        image, m = _area_prefilter(image, m, crop_size, scale)
    a = m.copy()
    a[:, 2] += a[:, :2].sum(1) * 0.5 - 0.5  # +0.5 centres in, +0.5 centres out
    if not image.flags.c_contiguous:
        image = np.ascontiguousarray(image)
    shape = (crop_size, crop_size, *image.shape[2:])
    direct = (
        out is not None
        and out.flags.c_contiguous
        and out.shape == shape
        and out.dtype == image.dtype
    )
    crop = cv2.warpAffine(
        image,
        a,
        (crop_size, crop_size),
        dst=out if direct else None,
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    if out is not None and crop is not out:  # OpenCV could not write into it
        out[...] = crop.reshape(out.shape)
        return out
    return crop


def _area_prefilter(image: np.ndarray, m: np.ndarray, crop_size: int, scale: float):
    """The region of `image` the crop `m` sees, box-averaged by the integer factor
    k = ceil(1 / (2 scale)), so that 1 to 2 of its pixels fall under a crop pixel, and the
    matrix from that smaller image to the crop (both unchanged if the crop sees none of the
    photo: it is then black either way). An integer factor is OpenCV's fast `INTER_AREA`
    path: a 640 x 480 photo for the palm detector's 192 px view in 0.08 ms instead of 1.1-2.7
    (this CPU)."""
    import cv2

    height, width = image.shape[:2]
    corners = np.array([[0, 0], [crop_size, 0], [0, crop_size], [crop_size, crop_size]], float)
    src = apply_affine(invert_affine(m), corners)
    x0, y0 = (max(0, math.floor(v) - 1) for v in src.min(0))
    x1, y1 = min(width, math.ceil(src[:, 0].max()) + 1), min(height, math.ceil(src[:, 1].max()) + 1)
    if x1 <= x0 or y1 <= y0:
        return image, m
    k = math.ceil(1.0 / (2.0 * scale))
    # Whole k x k blocks: the region grows to a multiple of k (towards the far side, else
    # the near side; what is left over at a photo smaller than k pixels is dropped).
    x0, x1 = _whole_blocks(x0, x1, k, width)
    y0, y1 = _whole_blocks(y0, y1, k, height)
    if x1 <= x0 or y1 <= y0:
        return image, m
    region = image[y0:y1, x0:x1]
    packed = region.itemsize * (region.shape[2] if region.ndim == 3 else 1)
    if region.strides[1] != packed or region.strides[-1] != region.itemsize:
        region = np.ascontiguousarray(region)  # else a view: OpenCV reads rows at any stride
    small = cv2.resize(region, ((x1 - x0) // k, (y1 - y0) // k), interpolation=cv2.INTER_AREA)
    # crop = m @ image = m @ S^-1 @ small, with small = S @ image = (image - (x0, y0)) / k
    s_inv = np.array([[k, 0.0, x0], [0.0, k, y0], [0.0, 0.0, 1.0]])
    return small, m @ s_inv


def _whole_blocks(lo: int, hi: int, k: int, limit: int) -> tuple[int, int]:
    """(lo, hi) of [lo, hi) widened to a multiple of k pixels inside [0, limit), if it can be:
    first hi up, then lo down; else narrowed to the multiple below."""
    short = -(hi - lo) % k
    grow = min(short, limit - hi)
    hi += grow
    lo -= min(short - grow, lo)
    hi -= (hi - lo) % k
    return lo, hi


def intrinsics(focal_length: float, principal_point) -> np.ndarray:
    """Pinhole matrix K (3, 3) for one camera."""
    cx, cy = (float(v) for v in np.asarray(principal_point).reshape(2))
    return np.array([[focal_length, 0.0, cx], [0.0, focal_length, cy], [0.0, 0.0, 1.0]])
