"""The landmark network's errors as a sampling model (torch), measured by `measure`.

Applied to *clean* keypoints of our hand layer (our asset's definitions) to make what
MediaPipe's landmark network would report for that hand:
1. definition offset: MediaPipe's joints are not our asset's bone heads; a fixed offset per
   keypoint in the hand frame (`offset_mm`, rotated by the global orientation) moves both the
   2D and the 3D points;
2. 2D: per-keypoint Gaussian noise with a per-level sigma (units of the keypoint box's
   longer side), scaled per hand by a log-normal factor (some hands read worse than others),
   plus outliers: single keypoints, and whole fingers (occlusion, a finger read as its
   neighbour), displaced by `outlier_sigma` box sides;
3. 3D world landmarks: a global rotation error (fixed part + spread), a global log-normal
   scale error (MediaPipe's world landmarks have no absolute scale guarantee), per-axis
   Gaussian noise, and the outliers of the 2D points carried into 3D (same displacement in
   x, y, a random one in z).
Levels (OpenPose keypoints): 0 wrist, 1 MCP / thumb CMC, 2 PIP / thumb MCP, 3 DIP / IP, 4 tip.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from handtex.skeleton import NUM_KEYPOINTS
from training.rotations import axis_angle_to_matrix

KEYPOINT_LEVEL = np.array([0] + [1, 2, 3, 4] * 5)
FINGER_KEYPOINTS = [list(range(1 + 4 * f, 5 + 4 * f)) for f in range(5)]


@dataclass
class NoiseConfig:
    """Attributes (defaults: see configs/keypoints_cpu.yaml for the measured values):
    sigma_2d: per-level 2D sigma, keypoint box sides; hand_scale_log_std: log-normal spread
    of a hand's noise factor; outlier_rate: per keypoint; finger_outlier_rate: per finger;
    outlier_sigma: outlier displacement, box sides; world_sigma_mm: per-axis world noise;
    world_rotation_deg_mean, world_rotation_deg_std: the world landmarks' rotation against
    the truth about their centroid, a rotation vector in degrees: a fixed part and a
    per-axis Gaussian spread;
    world_scale_mean, world_scale_log_std: median and log-normal spread of the world
    landmarks' global scale against the truth;
    offset_mm: (21, 3) MediaPipe minus our asset, hand frame, mm (empty = none);
    clean_prob: share of hands drawn without noise (keeps the noiseless case learnt)."""

    sigma_2d: list[float] = field(default_factory=lambda: [0.03, 0.03, 0.025, 0.025, 0.03])
    hand_scale_log_std: float = 0.4
    outlier_rate: float = 0.04
    finger_outlier_rate: float = 0.04
    outlier_sigma: float = 0.12
    world_sigma_mm: float = 5.0
    world_rotation_deg_mean: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    world_rotation_deg_std: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    world_scale_mean: float = 1.0
    world_scale_log_std: float = 0.08
    offset_mm: list[list[float]] = field(default_factory=list)
    clean_prob: float = 0.05


def _normal(gen: torch.Generator, *shape: int) -> torch.Tensor:
    return torch.randn(*shape, generator=gen)


def definition_offset(cfg: NoiseConfig, global_orient: torch.Tensor) -> torch.Tensor:
    """(B, 21, 3) metres: the hand-frame offset turned into the camera frame."""
    b = global_orient.shape[0]
    if not cfg.offset_mm:
        return global_orient.new_zeros(b, NUM_KEYPOINTS, 3)
    off = torch.tensor(cfg.offset_mm, dtype=global_orient.dtype) / 1000.0
    return torch.einsum("bij,kj->bki", global_orient.reshape(b, 3, 3), off)


def corrupt(
    cfg: NoiseConfig, gen: torch.Generator, keypoints_px: torch.Tensor, world: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Noisy 2D keypoints and world landmarks from offset-applied clean ones.

    Args:
        keypoints_px: (B, 21, 2) image pixels; world: (B, 21, 3) metres, camera axes.
    Returns:
        (B, 21, 2) pixels and (B, 21, 3) metres (not re-centred).
    """
    b = keypoints_px.shape[0]
    side = (keypoints_px.amax(1) - keypoints_px.amin(1)).amax(-1)  # (B,) pixels
    hand_size = (world.amax(1) - world.amin(1)).amax(-1)  # (B,) metres, same extent in 3D
    px_to_m = (hand_size / side.clamp_min(1e-6))[:, None, None]
    clean = (torch.rand(b, generator=gen) < cfg.clean_prob).float()[:, None, None]
    factor = torch.exp(cfg.hand_scale_log_std * _normal(gen, b))[:, None, None]
    sigma = torch.tensor(cfg.sigma_2d, dtype=keypoints_px.dtype)[KEYPOINT_LEVEL]
    d2 = _normal(gen, b, NUM_KEYPOINTS, 2) * sigma[None, :, None] * factor
    # outliers: single keypoints and whole fingers, displaced together
    single = torch.rand(b, NUM_KEYPOINTS, generator=gen) < cfg.outlier_rate
    finger = torch.rand(b, 5, generator=gen) < cfg.finger_outlier_rate
    per_kp = torch.zeros(b, NUM_KEYPOINTS, dtype=torch.bool)
    shift = torch.zeros(b, NUM_KEYPOINTS, 3)
    finger_shift = _normal(gen, b, 5, 3) * cfg.outlier_sigma
    for f, idx in enumerate(FINGER_KEYPOINTS):
        # the finger drifts more towards its tip: 0.25, 0.5, 0.75, 1 of the shift
        ramp = torch.linspace(0.25, 1.0, 4)[None, :, None]
        shift[:, idx] += finger[:, f, None, None] * finger_shift[:, f, None] * ramp
        per_kp[:, idx] |= finger[:, f, None]
    shift += single[..., None] * _normal(gen, b, NUM_KEYPOINTS, 3) * cfg.outlier_sigma
    d2 = (d2 + shift[..., :2]) * side[:, None, None]
    noisy_px = keypoints_px + (1.0 - clean) * d2
    scale = cfg.world_scale_mean * torch.exp(cfg.world_scale_log_std * _normal(gen, b))
    scale = scale[:, None, None]
    centre = world.mean(1, keepdim=True)
    d3 = _normal(gen, b, NUM_KEYPOINTS, 3) * cfg.world_sigma_mm / 1000.0
    d3 = d3 * factor + shift * side[:, None, None] * px_to_m
    spread = torch.tensor(cfg.world_rotation_deg_std)
    rotvec = torch.tensor(cfg.world_rotation_deg_mean) + spread * _normal(gen, b, 3)
    rot = axis_angle_to_matrix(torch.deg2rad(rotvec) * (1.0 - clean[:, 0]))  # (B, 3, 3)
    turned = torch.einsum("bij,bkj->bki", rot, world - centre)
    noisy_world = centre + turned * (1.0 + (scale - 1.0) * (1.0 - clean))
    noisy_world = noisy_world + (1.0 - clean) * d3
    return noisy_px, noisy_world
