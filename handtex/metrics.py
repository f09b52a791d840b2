"""Texture metrics (numpy, torch-free): L1 in 0-255 and SSIM over the valid UV texels.

Pose and mesh metrics live in `handtex.pose_metrics`. Textures are (H, W, 3) float RGB in
[0, 1] with an (H, W) bool mask of valid texels (`HandAsset.uv_mask`).
SSIM follows Wang et al. 2004 as the field computes it (skimage / pytorch-msssim defaults):
Gaussian window sigma 1.5 truncated at 11 x 11, K1 = 0.01, K2 = 0.03, data range 1, per
channel, averaged. Texels outside the mask are set to 0 in both images first (the UV atlas
background carries no texture), and the SSIM map is averaged over the valid texels only.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

SSIM_SIGMA = 1.5
SSIM_RADIUS = 5  # 11 x 11 window
K1, K2 = 0.01, 0.03


def _as_mask(mask: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    m = np.ones(shape[:2], bool) if mask is None else np.asarray(mask, bool)
    if m.shape != shape[:2]:
        raise ValueError(f"mask {m.shape} does not match texture {shape}")
    if not m.any():
        raise ValueError("mask selects no texel")
    return m


def l1_255(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean absolute error in 0-255 units over valid texels and channels.

    Args:
        pred, target: (H, W, C) float in [0, 1]; mask: (H, W) bool or None (all texels).
    """
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    m = _as_mask(mask, pred.shape)
    return float(np.abs(pred[m] - target[m]).mean() * 255.0)


def ssim_map(a: np.ndarray, b: np.ndarray, data_range: float = 1.0) -> np.ndarray:
    """Per-pixel SSIM of two (H, W) single-channel images."""

    def blur(x: np.ndarray) -> np.ndarray:
        return gaussian_filter(x, SSIM_SIGMA, mode="reflect", truncate=SSIM_RADIUS / SSIM_SIGMA)

    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    mu_a, mu_b = blur(a), blur(b)
    var_a = blur(a * a) - mu_a**2
    var_b = blur(b * b) - mu_b**2
    cov = blur(a * b) - mu_a * mu_b
    num = (2 * mu_a * mu_b + c1) * (2 * cov + c2)
    return num / ((mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2))


def ssim(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean SSIM over valid texels, averaged over channels (see module docstring).

    Args:
        pred, target: (H, W, C) float in [0, 1]; mask: (H, W) bool or None.
    """
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    m = _as_mask(mask, pred.shape)
    pred, target = pred * m[..., None], target * m[..., None]
    maps = [ssim_map(pred[..., c], target[..., c]) for c in range(pred.shape[-1])]
    return float(np.mean([s[m].mean() for s in maps]))
