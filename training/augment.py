"""HaMeR-style training augmentation of `HandSample`s: scale, in-plane rotation, shift, colour.

A draw is a 2D similarity A of the crop about its centre c (pixels, x right, y down):
p' = c + s R(theta) (p - c) + t. The image (and hand mask) are re-warped with A and
`keypoints_2d` mapped by it. An in-plane image rotation about the principal point is a camera
rotation about the optical axis, so the 3D side turns by R_z = [[R, 0], [0, 1]] (the same
2x2 R, acting on the camera's x right / y down axes): `vertices`, `keypoints_3d`, `cam_t`
and `global_orient` (R_z G). `intrinsics` K become A K R_z^T, which keeps K's projection of
the rotated points equal to A applied to the old pixels (for a pinhole K it is again a pinhole
matrix, with focal s f). Scale and shift are pure image-side changes (focal and principal
point), so root-relative 3D targets stay valid. No flip: every sample is already a right hand.
Draws are deterministic per (seed, index, epoch): `np.random.default_rng([seed, index, epoch])`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from PIL import Image

from handtex.camera import warp_crop
from training.data.sample import HandSample


@dataclass
class AugmentConfig:
    """HaMeR's defaults (its SCALE_FACTOR, ROT_FACTOR, ROT_AUG_RATE, TRANS_FACTOR, COLOR_SCALE).

    Attributes:
        enabled: off = samples pass through unchanged.
        scale_factor: s = 1 + clip(N(0, 1), -1, 1) * scale_factor.
        rot_factor: theta = clip(N(0, 1), -2, 2) * rot_factor degrees, with prob rot_prob.
        trans_factor: shift = clip(N(0, 1), -1, 1) * trans_factor * crop side, per axis.
        color_scale: per-channel gain in U[1 - color_scale, 1 + color_scale].
    """

    enabled: bool = True
    scale_factor: float = 0.3
    rot_factor: float = 30.0
    rot_prob: float = 0.6
    trans_factor: float = 0.02
    color_scale: float = 0.2


@dataclass
class AugmentDraw:
    """One draw: scale s, rotation theta (radians, image plane), shift (2,) pixels, gain (3,)."""

    scale: float
    theta: float
    shift: np.ndarray
    gain: np.ndarray


def draw(cfg: AugmentConfig, rng: np.random.Generator, crop_size: int) -> AugmentDraw:
    """Random augmentation parameters (always the same number of draws, so streams align)."""
    z = rng.standard_normal(4)
    rot = rng.random() < cfg.rot_prob
    gain = rng.uniform(1 - cfg.color_scale, 1 + cfg.color_scale, 3)
    theta = np.deg2rad(np.clip(z[1], -2, 2) * cfg.rot_factor) if rot else 0.0
    return AugmentDraw(
        scale=float(1 + np.clip(z[0], -1, 1) * cfg.scale_factor),
        theta=float(theta),
        shift=np.clip(z[2:], -1, 1) * cfg.trans_factor * crop_size,
        gain=gain,
    )


def similarity(d: AugmentDraw, crop_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The draw's (2, 3) pixel map A and the (3, 3) camera rotation R_z."""
    c, s = np.cos(d.theta), np.sin(d.theta)
    rot2 = np.array([[c, -s], [s, c]])
    centre = np.full(2, crop_size / 2.0)
    a = np.concatenate([d.scale * rot2, (centre - d.scale * rot2 @ centre + d.shift)[:, None]], 1)
    rz = np.eye(3)
    rz[:2, :2] = rot2
    return a, rz


def _axis_angle_rotate(rz: np.ndarray, axis_angle: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return (Rotation.from_matrix(rz) * Rotation.from_rotvec(axis_angle)).as_rotvec()


def apply(sample: HandSample, d: AugmentDraw) -> HandSample:
    """Apply one draw to a sample (see the module docstring for the geometry)."""
    size = sample.image.shape[0]
    a, rz = similarity(d, size)
    image = warp_crop(sample.image, a, size).astype(np.float32) * d.gain
    kp2 = sample.keypoints_2d.copy()
    kp2[:, :2] = kp2[:, :2] @ a[:, :2].T + a[:, 2]
    kp3 = sample.keypoints_3d.copy()
    kp3[:, :3] = kp3[:, :3] @ rz.T
    changes = dict(
        image=np.clip(image, 0, 255).round().astype(np.uint8),
        keypoints_2d=kp2.astype(np.float32),
        keypoints_3d=kp3.astype(np.float32),
        global_orient=_axis_angle_rotate(rz, sample.global_orient).astype(np.float32),
    )
    if sample.vertices is not None:
        changes["vertices"] = (sample.vertices @ rz.T).astype(np.float32)
    if sample.cam_t is not None:
        changes["cam_t"] = (rz @ sample.cam_t).astype(np.float32)
    if sample.intrinsics is not None:
        a3 = np.vstack([a, [0.0, 0.0, 1.0]])
        changes["intrinsics"] = (a3 @ sample.intrinsics @ rz.T).astype(np.float32)
    if sample.hand_mask is not None:
        inv = np.linalg.inv(np.vstack([a, [0.0, 0.0, 1.0]]))[:2]
        mask = Image.fromarray(sample.hand_mask.astype(np.uint8) * 255).transform(
            (size, size),
            Image.Transform.AFFINE,
            inv.reshape(-1).tolist(),
            resample=Image.Resampling.NEAREST,
        )
        changes["hand_mask"] = np.asarray(mask) > 127
    return dataclasses.replace(sample, **changes)


def augment(
    sample: HandSample, cfg: AugmentConfig, seed: int, index: int, epoch: int
) -> HandSample:
    """`sample` augmented by the draw of (seed, index, epoch); unchanged when disabled."""
    if not cfg.enabled:
        return sample
    rng = np.random.default_rng([seed, index, epoch])
    return apply(sample, draw(cfg, rng, sample.image.shape[0]))
