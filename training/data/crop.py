"""Full image + hand box + annotations -> one `HandSample`: the crop every loader shares.

One implementation of HaMeR's crop for every source (real loaders, the synthetic
engine's full-image variant): a square of side `box_size` around `box_center`
warped to CROP_SIZE with `handtex.camera.crop_matrix`, mirrored when the hand is a
left one (`flip=not right`), so every sample shows a right hand. What goes with the
mirror: 2D keypoints go through the same affine (no joint permutation: a hand's 21
keypoints map onto themselves, HaMeR's FLIP_KEYPOINT_PERMUTATION is the identity);
3D points (keypoints, vertices, translation) get x -> -x; axis-angle poses get
(x, y, z) -> (x, -y, -z) (`handtex.mirror`). 3D quantities stay in the frame the
caller gives them (the source camera, metres, as `HandSample` states); given the
source intrinsics K, the crop's exact pinhole matrix is A K (A: the crop affine as
3x3), times diag(-1, 1, 1) on the right for a mirrored crop, so that the mirrored
3D points project onto the mirrored 2D keypoints.
Box helpers turn HaMeR's `center`/`scale` (box = 200 * scale pixels) or keypoints
into the crop centre and side. Source pixel coordinates are used as stored: HaMeR's
cv2 pipeline puts pixel centres at integers where this project puts them at +0.5, a
difference of at most half a source pixel that is not corrected here.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from handtex.camera import (
    BBOX_RESCALE,
    CROP_SIZE,
    apply_affine,
    bbox_to_crop,
    crop_matrix,
    warp_crop,
)
from handtex.mirror import mirror_axis_angle, mirror_points
from handtex.skeleton import NUM_BETAS, NUM_HAND_POSE_JOINTS, NUM_KEYPOINTS
from training.data.sample import HandSample

HAMER_SCALE_UNIT = 200.0  # HaMeR stores box sizes as `scale` = pixels / 200 (a body-era habit)
MANO_POSE_DIM = 3 * (NUM_HAND_POSE_JOINTS + 1)  # global orient + 15 joints, axis-angle


def read_rgb(source: str | Path | bytes, exif_transpose: bool = False) -> np.ndarray:
    """Decode an image file (path or encoded bytes) to (H, W, 3) uint8 RGB.

    `exif_transpose` applies the EXIF orientation, as `cv2.imread` does: use it where
    the annotations were made on cv2-loaded images (HaMeR's .npz evaluation sets);
    webdataset (HaMeR's shards) decodes with PIL, which does not.
    """
    from PIL import Image, ImageOps

    with Image.open(io.BytesIO(source) if isinstance(source, bytes) else source) as img:
        if exif_transpose:
            img = ImageOps.exif_transpose(img)
        return np.asarray(img.convert("RGB"))


def split_mano_pose(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """HaMeR/FreiHAND pose (48,) axis-angle -> global_orient (3,), hand_pose (45,) float32."""
    pose = np.asarray(pose, np.float32).reshape(-1)
    if pose.size != MANO_POSE_DIM:
        raise ValueError(f"MANO pose must have {MANO_POSE_DIM} values, got {pose.size}")
    return pose[:3].copy(), pose[3:].copy()


def expand_to_aspect(box_wh: np.ndarray, aspect_wh: tuple[float, float]) -> np.ndarray:
    """Grow a box (2,) = (w, h) along one axis until w / h equals aspect_wh[0] / aspect_wh[1]."""
    w, h = (float(v) for v in box_wh)
    wt, ht = aspect_wh
    if h * wt < ht * w:  # too wide for the target: grow h
        return np.array([w, w * ht / wt])
    return np.array([max(h * wt / ht, w), h])


def box_from_center_scale(
    center: np.ndarray,
    scale: np.ndarray | float,
    rescale: float = BBOX_RESCALE,
    aspect_wh: tuple[float, float] | None = None,
) -> tuple[np.ndarray, float]:
    """HaMeR's (center, scale) box -> crop centre (2,) and crop side in pixels.

    The box is `HAMER_SCALE_UNIT * scale` pixels, (w, h) or one value for both; with
    `aspect_wh` it is first grown to that aspect (HaMeR's `expand_to_aspect_ratio`,
    its ViT backbone's 192:256); side = rescale * max(w, h).
    """
    wh = HAMER_SCALE_UNIT * np.broadcast_to(np.asarray(scale, np.float64).reshape(-1), (2,))
    if aspect_wh is not None:
        wh = expand_to_aspect(wh, aspect_wh)
    side = float(rescale * wh.max())
    if not side > 0:
        raise ValueError(f"box side must be positive, got {side} from scale {scale}")
    return np.asarray(center, np.float32).reshape(2), side


def box_from_keypoints(
    keypoints_2d: np.ndarray, rescale: float = BBOX_RESCALE, min_confidence: float = 0.0
) -> tuple[np.ndarray, float]:
    """Tight box of the keypoints (21, 2|3) with confidence > min_confidence -> centre, side.

    Side = rescale * the longer side of the tight box (the design's crop convention).
    """
    kp = np.asarray(keypoints_2d, np.float64)
    ok = kp[:, 2] > min_confidence if kp.shape[1] > 2 else np.ones(len(kp), bool)
    if not ok.any():
        raise ValueError("no keypoint with positive confidence to put a box around")
    pts = kp[ok, :2]
    centre, side = bbox_to_crop(np.concatenate([pts.min(0), pts.max(0)]), rescale)
    if not side > 0:
        raise ValueError("keypoints span an empty box")
    return centre.astype(np.float32), float(side)


def crop_intrinsics(intrinsics: np.ndarray, matrix: np.ndarray, mirrored: bool) -> np.ndarray:
    """Full-image K (3, 3) + crop affine (2, 3) -> (3, 3) K of the crop, for the (mirrored) points.

    With mirroring, the crop pixel of a source point p is A K p = A K M (M p), M = diag(-1, 1, 1),
    and M p is the point the sample stores.
    """
    k = np.vstack([matrix, [0.0, 0.0, 1.0]]) @ np.asarray(intrinsics, np.float64).reshape(3, 3)
    return k @ np.diag([-1.0, 1.0, 1.0]) if mirrored else k


def _points_3d(points: np.ndarray | None, n: int, mirrored: bool) -> np.ndarray:
    """(n, 3) points, or (n, 4) with confidence, -> (n, 4) float32 (x negated if mirrored)."""
    out = np.zeros((n, 4), np.float32)
    if points is None:
        return out
    points = np.asarray(points, np.float32)
    out[:, :3] = mirror_points(points[:, :3]) if mirrored else points[:, :3]
    out[:, 3] = points[:, 3] if points.shape[1] > 3 else 1.0
    return out


def crop_hand_sample(
    image: np.ndarray,
    box_center: np.ndarray,
    box_size: float,
    right: bool,
    keypoints_2d: np.ndarray | None = None,
    *,
    keypoints_3d: np.ndarray | None = None,
    keypoint_visible: np.ndarray | None = None,
    global_orient: np.ndarray | None = None,
    hand_pose: np.ndarray | None = None,
    betas: np.ndarray | None = None,
    has_pose: bool = False,
    has_betas: bool | None = None,
    cam_t: np.ndarray | None = None,
    intrinsics: np.ndarray | None = None,
    vertices: np.ndarray | None = None,
    hand_mask: np.ndarray | None = None,
    texture: np.ndarray | None = None,
    texture_mask: np.ndarray | None = None,
    name: str = "",
    crop_size: int = CROP_SIZE,
) -> HandSample:
    """Crop one hand out of a full image into a `HandSample` (mirrored if left).

    Args:
        image: (H, W, 3) uint8 RGB full image.
        box_center: (2,) crop centre, full-image pixels; box_size: crop side in pixels
            (already rescaled: see `box_from_center_scale`, `box_from_keypoints`).
        right: False for a left hand: the crop and everything below are mirrored.
        keypoints_2d: (21, 3) full-image pixels + confidence, OpenPose order (None: all 0).
        keypoints_3d: (21, 3) or (21, 4) metres (+ confidence, 1 if absent), any camera
            frame; passed through (x negated for a left hand). None: zeros.
        keypoint_visible: (21,) bool source labels (None: all True). The sample's label is
            this AND confidence > 0 AND inside the full image AND inside the crop.
        global_orient: (3,), hand_pose: (45,) or (15, 3) axis-angle; betas: (10,).
        cam_t: (3,) hand translation; vertices: (V, 3); both in the caller's camera frame.
        intrinsics: (3, 3) full-image pinhole K of that camera, if known: the sample gets
            the crop's (`crop_intrinsics`).
        hand_mask: (H, W) bool full-image mask of the hand, warped like the image.
        texture: (224, 224, 3) float in [0, 1], texture_mask: (224, 224) bool: UV space,
            passed through (the asset's UV layout is the same for a mirrored hand).
    Returns:
        HandSample with a (crop_size, crop_size, 3) crop and crop-pixel keypoints.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"{name}: image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    height, width = image.shape[:2]
    mirrored = not bool(right)
    center = np.asarray(box_center, np.float32).reshape(2)
    matrix = crop_matrix(center, box_size, crop_size=crop_size, flip=mirrored)
    crop = warp_crop(image, matrix, crop_size=crop_size)

    kp2d = np.zeros((NUM_KEYPOINTS, 3), np.float32)
    if keypoints_2d is not None:
        full = np.asarray(keypoints_2d, np.float64)
        if full.shape != (NUM_KEYPOINTS, 3):
            raise ValueError(f"{name}: keypoints_2d must be (21, 3), got {full.shape}")
        kp2d[:, :2] = apply_affine(matrix, full[:, :2])
        kp2d[:, 2] = full[:, 2]
        in_image = (
            (full[:, 0] >= 0) & (full[:, 0] < width) & (full[:, 1] >= 0) & (full[:, 1] < height)
        )
    else:
        in_image = np.zeros(NUM_KEYPOINTS, bool)
    in_crop = ((kp2d[:, :2] >= 0) & (kp2d[:, :2] < crop_size)).all(axis=1)
    labelled = True if keypoint_visible is None else np.asarray(keypoint_visible, bool)
    visible = labelled & (kp2d[:, 2] > 0) & in_image & in_crop

    go = np.zeros(3, np.float32) if global_orient is None else np.asarray(global_orient, np.float32)
    hp = np.zeros(45, np.float32) if hand_pose is None else np.asarray(hand_pose, np.float32)
    hp = hp.reshape(3 * NUM_HAND_POSE_JOINTS)
    if mirrored:
        go = mirror_axis_angle(go.reshape(-1, 3)).reshape(3)
        hp = mirror_axis_angle(hp.reshape(-1, 3)).reshape(-1)
    beta = np.zeros(NUM_BETAS, np.float32) if betas is None else np.asarray(betas, np.float32)

    def points(p: np.ndarray | None) -> np.ndarray | None:
        if p is None:
            return None
        p = np.asarray(p, np.float32)
        return (mirror_points(p) if mirrored else p).astype(np.float32)

    k_crop = None
    if intrinsics is not None:
        k_crop = crop_intrinsics(intrinsics, matrix, mirrored).astype(np.float32)
    mask = None
    if hand_mask is not None:
        warped = warp_crop(np.asarray(hand_mask, bool).astype(np.uint8) * 255, matrix, crop_size)
        mask = warped >= 128

    return HandSample(
        image=crop,
        keypoints_2d=kp2d,
        keypoints_3d=_points_3d(keypoints_3d, NUM_KEYPOINTS, mirrored),
        keypoint_visible=visible,
        box_center=center,
        box_size=float(box_size),
        image_size=np.array([width, height], np.float32),
        right=bool(right),
        global_orient=go.astype(np.float32),
        hand_pose=hp.astype(np.float32),
        betas=beta.reshape(NUM_BETAS).astype(np.float32),
        has_pose=bool(has_pose),
        has_betas=bool(betas is not None if has_betas is None else has_betas),
        cam_t=points(None if cam_t is None else np.asarray(cam_t).reshape(3)),
        intrinsics=k_crop,
        vertices=points(vertices),
        texture=None if texture is None else np.asarray(texture, np.float32),
        texture_mask=None if texture_mask is None else np.asarray(texture_mask, bool),
        hand_mask=mask,
        name=name,
    )
