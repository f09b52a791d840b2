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


def uv_to_index(uv: np.ndarray, size: int) -> np.ndarray:
    """UV (L, 2) -> (L,) flat id (row * size + col) of the texel of a square texture each
    falls in, clamped to the texture (computed in float64)."""
    xy = np.floor(uv_to_texel(np.asarray(uv, np.float64), size, size)).astype(np.int64)
    np.clip(xy, 0, size - 1, out=xy)
    return xy[:, 1] * size + xy[:, 0]


def texel_centres_uv(height: int, width: int) -> np.ndarray:
    """UV of every texel centre, (H, W, 2)."""
    cols = (np.arange(width) + 0.5) / width
    rows = 1.0 - (np.arange(height) + 0.5) / height
    u, v = np.meshgrid(cols, rows)
    return np.stack([u, v], axis=-1)


def uv_rasterize(uvs: np.ndarray, faces_uv: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Rasterize the UV layout: which face covers each texel centre, and where.

    Texels on a shared edge go to the later face (a deterministic, arbitrary choice).

    Args:
        uvs: (Vt, 2) UV points.
        faces_uv: (F, 3) corner ids into `uvs`.
        size: texture side (square).
    Returns:
        face_id (size, size) int64, -1 outside every triangle, row 0 at the top (v near 1);
        bary (size, size, 3) float64 barycentrics of the texel centre in that face.
    """
    tri = uv_to_texel(np.asarray(uvs, np.float64)[faces_uv], size, size)  # (F, 3, 2)
    face_id = np.full((size, size), -1, dtype=np.int64)
    bary = np.zeros((size, size, 3))
    lo = np.clip(np.floor(tri.min(1) - 0.5).astype(int), 0, size - 1)
    hi = np.clip(np.ceil(tri.max(1) - 0.5).astype(int), 0, size - 1)
    eps = 1e-9
    for f, ((a, b, c), (x0, y0), (x1, y1)) in enumerate(zip(tri, lo, hi, strict=True)):
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if abs(area) < eps:
            continue
        xs, ys = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
        w0 = ((b[0] - xs) * (c[1] - ys) - (b[1] - ys) * (c[0] - xs)) / area
        w1 = ((c[0] - xs) * (a[1] - ys) - (c[1] - ys) * (a[0] - xs)) / area
        w2 = 1.0 - w0 - w1
        inside = (w0 >= -eps) & (w1 >= -eps) & (w2 >= -eps)
        rows, cols = np.nonzero(inside)
        face_id[y0 + rows, x0 + cols] = f
        bary[y0 + rows, x0 + cols] = np.stack([w0, w1, w2], -1)[rows, cols]
    return face_id, bary


def uv_attribute_map(
    uvs: np.ndarray, faces_uv: np.ndarray, corner_values: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Bake a per-corner attribute into texture space (e.g. 3D rest position per texel).

    Args:
        corner_values: (F, 3, C) value at each face corner.
    Returns:
        (size, size, C) interpolated values (0 outside), (size, size) bool coverage.
    """
    face_id, bary = uv_rasterize(uvs, faces_uv, size)
    covered = face_id >= 0
    out = np.zeros((size, size, corner_values.shape[-1]))
    out[covered] = np.einsum("nk,nkc->nc", bary[covered], corner_values[face_id[covered]])
    return out, covered


def uv_coverage_mask(uvs: np.ndarray, faces_uv: np.ndarray, size: int) -> np.ndarray:
    """Texels whose centre lies inside (or on the edge of) at least one UV triangle.

    Returns:
        (size, size) bool mask, row 0 at the top (v near 1).
    """
    return uv_rasterize(uvs, faces_uv, size)[0] >= 0
