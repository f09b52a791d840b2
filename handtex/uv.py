"""UV-space conventions and coverage: u right, v up, texture row = (1 - v) * H.

Texel (row r, col c) of an H x W texture has its centre at
u = (c + 0.5) / W, v = 1 - (r + 0.5) / H. Every conversion between UV and
texture pixels goes through `uv_to_texel` / `texel_centres_uv`.
"""

from __future__ import annotations

import numpy as np


def uv_to_texel(uv: np.ndarray, height: int, width: int) -> np.ndarray:
    """UV (..., 2) -> continuous texel coordinates (..., 2) as (x=col, y=row), centres at +0.5."""
    uv = np.asarray(uv)
    return np.stack([uv[..., 0] * width, (1.0 - uv[..., 1]) * height], axis=-1)


def texel_centres_uv(height: int, width: int) -> np.ndarray:
    """UV of every texel centre, (H, W, 2)."""
    cols = (np.arange(width) + 0.5) / width
    rows = 1.0 - (np.arange(height) + 0.5) / height
    u, v = np.meshgrid(cols, rows)
    return np.stack([u, v], axis=-1)


def uv_coverage_mask(uvs: np.ndarray, faces_uv: np.ndarray, size: int) -> np.ndarray:
    """Texels whose centre lies inside (or on the edge of) at least one UV triangle.

    Args:
        uvs: (Vt, 2) UV points.
        faces_uv: (F, 3) corner ids into `uvs`.
        size: texture side (square).
    Returns:
        (size, size) bool mask, row 0 at the top (v near 1).
    """
    tri = uv_to_texel(np.asarray(uvs, np.float64)[faces_uv], size, size)  # (F, 3, 2)
    mask = np.zeros((size, size), dtype=bool)
    lo = np.clip(np.floor(tri.min(1) - 0.5).astype(int), 0, size - 1)
    hi = np.clip(np.ceil(tri.max(1) - 0.5).astype(int), 0, size - 1)
    eps = 1e-9
    for (a, b, c), (x0, y0), (x1, y1) in zip(tri, lo, hi, strict=True):
        xs, ys = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if abs(area) < eps:
            continue
        w0 = (b[0] - xs) * (c[1] - ys) - (b[1] - ys) * (c[0] - xs)
        w1 = (c[0] - xs) * (a[1] - ys) - (c[1] - ys) * (a[0] - xs)
        w2 = area - w0 - w1
        s = np.sign(area)
        inside = (s * w0 >= -eps) & (s * w1 >= -eps) & (s * w2 >= -eps)
        mask[y0 : y1 + 1, x0 : x1 + 1] |= inside
    return mask
