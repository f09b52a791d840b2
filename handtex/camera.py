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


def invert_affine(m: np.ndarray) -> np.ndarray:
    """Inverse of a (2, 3) affine."""
    full = np.vstack([m, [0.0, 0.0, 1.0]])
    return np.linalg.inv(full)[:2]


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


def warp_crop(image, matrix: np.ndarray, crop_size: int = CROP_SIZE) -> np.ndarray:
    """Warp an (H, W, C) uint8 image with a `crop_matrix` into (crop, crop, C), bilinear.

    Outside the image is black, as in HaMeR's crops. `image` may also be a PIL image: several
    crops of one large photo then share one conversion (a copy of the whole photo each).
    """
    from PIL import Image

    inv = invert_affine(matrix)  # PIL asks, for each output pixel, where to read
    if isinstance(image, Image.Image):
        pil = image
    else:
        pil = Image.fromarray(np.ascontiguousarray(image))
    out = pil.transform(
        (crop_size, crop_size), Image.Transform.AFFINE, inv.reshape(-1).tolist(),
        resample=Image.Resampling.BILINEAR,
    )  # fmt: skip
    return np.asarray(out)


def intrinsics(focal_length: float, principal_point) -> np.ndarray:
    """Pinhole matrix K (3, 3) for one camera."""
    cx, cy = (float(v) for v in np.asarray(principal_point).reshape(2))
    return np.array([[focal_length, 0.0, cx], [0.0, focal_length, cy], [0.0, 0.0, 1.0]])
