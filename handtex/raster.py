"""Numpy twin of the torch renderer (`training.render`) for torch-free code: one image at a time.

Conventions are the torch renderer's and a test holds the two together: OpenCV camera
(x right, y down, z forward, metres); pixels x right, y down, origin at the top-left corner,
centres at +0.5; x_pix = fx X / Z + cx. A pixel belongs to the nearest triangle whose closed
interior contains its centre (1/z interpolated linearly in screen space, exact depth ties to
the smallest face id); both windings are drawn, no backface culling. UVs: u right, v up,
texture row = (1 - v) H (handtex.uv); `sample_texture` is bilinear with texel centres at +0.5
and border clamping, exactly torch's `grid_sample(align_corners=False, padding_mode="border")`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Same packed z-buffer key as the torch rasterizer: float32 bits of 1/z, then 2^31-1-face id.
_FACE_MASK = (1 << 31) - 1


@dataclass
class Fragments:
    """What `rasterize` sees at each pixel.

    Attributes:
        face_id: (H, W) int64 visible face, -1 for background.
        bary: (H, W, 3) perspective-correct barycentrics, 0 on background.
        depth: (H, W) camera z, 0 on background.
    """

    face_id: np.ndarray
    bary: np.ndarray
    depth: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool, True where a face is visible."""
        return self.face_id >= 0


def project(verts_cam: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Camera-frame points (V, 3) and K (3, 3) -> screen space (V, 3) = (x_pix, y_pix, z_cam)."""
    verts_cam = np.asarray(verts_cam, np.float64)
    hom = verts_cam @ np.asarray(intrinsics, np.float64).T
    z = verts_cam[:, 2:3]
    return np.concatenate([hom[:, :2] / z, z], axis=1)


def _signed_area(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Corner coordinates x, y (3, F) -> (F,) twice the triangles' signed pixel areas (< 0:
    CCW on screen)."""
    return (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0])


def _edge_coefficients(
    x: np.ndarray, y: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Corners x, y, z (3, F) -> (4, 3, F) affine maps (a, b, c) of l0, l1, l2, 1/z over the
    screen (laid out one contiguous (F,) row per coefficient: what is gathered from them is
    gathered a row at a time); and twice the signed areas (F,)."""
    area = _signed_area(x, y)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_area = np.where(area != 0, 1.0 / np.where(area != 0, area, 1.0), 0.0)
        coef = np.empty((4, 3, x.shape[1]))
        for k in range(2):
            i, j = (k + 1) % 3, (k + 2) % 3
            coef[k, 0] = (y[i] - y[j]) * inv_area
            coef[k, 1] = (x[j] - x[i]) * inv_area
            coef[k, 2] = (x[i] * y[j] - x[j] * y[i]) * inv_area
        # l2 = 1 - l0 - l1, and 1/z in the same operation order as the torch rasterizer, so the
        # two agree bit for bit in float64.
        coef[2] = -(coef[0] + coef[1])
        coef[2, 2] += 1.0
        w = 1.0 / np.where(z != 0, z, 1.0)
        w0, w1 = w[0] - w[2], w[1] - w[2]
        coef[3] = coef[0] * w0 + coef[1] * w1
        coef[3, 2] += w[2]
    return coef, area


def _min_of(*columns: np.ndarray) -> np.ndarray:
    """Elementwise minimum of a few arrays. numpy's `a.min(1)` over a short axis (3 or 4)
    walks it with a slow inner loop: 5-10x this chain of `np.minimum` (same values)."""
    out = columns[0]
    for col in columns[1:]:
        out = np.minimum(out, col)
    return out


def _max_of(*columns: np.ndarray) -> np.ndarray:
    """Elementwise maximum of a few arrays (see `_min_of`)."""
    out = columns[0]
    for col in columns[1:]:
        out = np.maximum(out, col)
    return out


def rasterize(
    verts: np.ndarray,
    faces: np.ndarray,
    image_size: tuple[int, int],
    near: float = 1e-6,
    cull_backfaces: bool = False,
) -> Fragments:
    """Rasterize one mesh.

    Args:
        verts: (V, 3) screen-space vertices (x_pix, y_pix, z_cam), see `project`.
        faces: (F, 3) int vertex ids.
        image_size: (H, W).
        near: triangles with a vertex at z <= near are not drawn.
        cull_backfaces: skip triangles seen from behind (positive signed pixel area).
    Returns:
        `Fragments` with (H, W) face ids, (H, W, 3) barycentrics and (H, W) depth.
    """
    height, width = image_size
    verts = np.asarray(verts, np.float64)
    faces = np.asarray(faces, np.int64)
    # Corners coordinate-major, (3 coordinates, 3 corners, F): every per-face quantity below is
    # a contiguous (F,) row, and numpy's 1-D gathers and arithmetic on those are several
    # times its strided and multi-dimensional ones.
    corners = np.ascontiguousarray(verts.T).take(faces.T, axis=1)
    kept = None
    if cull_backfaces:
        # Dropped before any per-face work. Faces are numbered within `kept` from here on
        # (ascending, so depth ties still go to the smallest face id) and renumbered last.
        kept = np.flatnonzero(_signed_area(corners[0], corners[1]) < 0)  # CCW from outside
        corners = corners.take(kept, axis=2)
    x, y, z = corners
    coef, area = _edge_coefficients(x, y, z)
    lo_x, lo_y = _min_of(x[0], x[1], x[2]), _min_of(y[0], y[1], y[2])
    hi_x, hi_y = _max_of(x[0], x[1], x[2]), _max_of(y[0], y[1], y[2])
    first_x, first_y = np.maximum(np.ceil(lo_x - 0.5), 0), np.maximum(np.ceil(lo_y - 0.5), 0)
    last_x = np.minimum(np.floor(hi_x - 0.5), width - 1)
    last_y = np.minimum(np.floor(hi_y - 0.5), height - 1)
    rows = np.maximum(last_y - first_y + 1, 0)
    drawable = (last_x - first_x + 1 > 0) & (rows > 0) & (area != 0)
    drawable &= (z[0] > near) & (z[1] > near) & (z[2] > near)
    drawable &= np.isfinite(coef).all((0, 1))
    face = np.flatnonzero(drawable)

    # Faces -> box rows -> the exact run of covered pixels per row, with the torch rasterizer's
    # arithmetic (`row_bound_table`): on row centre y, l_k >= 0 bounds x by alpha_k y + beta_k.
    rows = rows.take(face).astype(np.int64)
    owner = np.repeat(np.arange(len(face)), rows)
    row = np.arange(len(owner)) - (np.cumsum(rows) - rows).take(owner)
    top = first_y.take(face)
    yc = top.take(owner) + 0.5 + row
    # Row bounds: the face's box column, then each edge's bound at the row's centre.
    lo = first_x.take(face).take(owner) + 0.5
    hi = last_x.take(face).take(owner) + 0.5
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(3):
            ea, eb, ec = coef[k, 0].take(face), coef[k, 1].take(face), coef[k, 2].take(face)
            safe = np.where(ea != 0, ea, 1.0)
            alpha, beta = -eb / safe, -ec / safe
            usable = np.isfinite(alpha) & np.isfinite(beta)
            lower, upper = (ea > 0) & usable, (ea < 0) & usable
            lo = np.maximum(
                lo,
                np.where(lower, beta, -np.inf).take(owner)
                + np.where(lower, alpha, 0.0).take(owner) * yc,
            )
            hi = np.minimum(
                hi,
                np.where(upper, beta, np.inf).take(owner)
                + np.where(upper, alpha, 0.0).take(owner) * yc,
            )
    px0 = np.ceil(lo - 0.5)
    count = np.maximum(np.floor(hi - 0.5) - px0 + 1, 0).astype(np.int64)
    q_x, q_y, q_c = (coef[3, j].take(face).take(owner) for j in range(3))
    q0 = q_x * (px0 + 0.5) + q_y * yc + q_c
    py = top.astype(np.int64).take(owner) + row

    run = np.repeat(np.arange(len(count)), count)
    step = np.arange(len(run)) - (np.cumsum(count) - count).take(run)
    inv_z = q0.take(run) + q_x.take(run) * step
    pixel = (py * width + px0.astype(np.int64)).take(run) + step
    key = inv_z.astype(np.float32).view(np.int32).astype(np.int64) << 32
    key |= _FACE_MASK - face.take(owner).take(run)
    best = np.full(height * width, np.iinfo(np.int64).min)
    np.maximum.at(best, pixel, key)
    pix = np.flatnonzero(best != np.iinfo(np.int64).min)
    winner = _FACE_MASK - (best.take(pix) & _FACE_MASK)
    face_id = np.full(height * width, -1, np.int64)
    face_id[pix] = winner if kept is None else kept.take(winner)

    # Perspective-correct barycentrics of the winners: l_k / z_k and 1/z are affine in screen.
    py, px = np.divmod(pix, width)
    cx, cy = px + 0.5, py + 0.5
    lin = [
        coef[k, 0].take(winner) * cx + coef[k, 1].take(winner) * cy + coef[k, 2].take(winner)
        for k in (0, 1, 3)
    ]
    b0 = lin[0] / z[0].take(winner) / lin[2]
    b1 = lin[1] / z[1].take(winner) / lin[2]
    bary = np.zeros((height * width, 3))
    depth = np.zeros(height * width)
    corner, at = bary.reshape(-1), pix * 3  # a view, written a barycentric at a time in 1-D
    corner[at], corner[at + 1], corner[at + 2] = b0, b1, 1.0 - (b0 + b1)
    depth[pix] = 1.0 / lin[2]
    return Fragments(
        face_id.reshape(height, width), bary.reshape(height, width, 3), depth.reshape(height, width)
    )


def interpolate_at(
    attr: np.ndarray,
    face_id: np.ndarray,
    bary: np.ndarray,
    ys: np.ndarray,
    xs: np.ndarray,
    faces: np.ndarray | None = None,
) -> np.ndarray:
    """Barycentric interpolation of per-vertex (V, C) (needs `faces`) or per-corner (F, 3, C)
    attributes at the foreground pixels (ys, xs) only (L,) -> (L, C): what `interpolate`
    gives there, without interpolating pixels that are then dropped."""
    attr = np.asarray(attr)
    # Flat indices: one 1-D gather per array instead of numpy's slower 2-D fancy indexing.
    pix = np.asarray(ys) * face_id.shape[1] + np.asarray(xs)
    face = face_id.reshape(-1)[pix]
    if attr.ndim == 2:
        if faces is None:
            raise ValueError("per-vertex attributes (V, C) need `faces`")
        corners = attr[np.asarray(faces)[face]]  # (L, 3, C): only the pixels' faces
    else:
        corners = attr[face]
    return np.einsum("mk,mkc->mc", bary.reshape(-1, 3)[pix], corners)


def interpolate(
    attr: np.ndarray, face_id: np.ndarray, bary: np.ndarray, faces: np.ndarray | None = None
) -> np.ndarray:
    """`interpolate_at` every foreground pixel; returns (H, W, C), 0 on background."""
    ys, xs = np.nonzero(face_id >= 0)
    at = interpolate_at(attr, face_id, bary, ys, xs, faces)
    out = np.zeros((*face_id.shape, at.shape[-1]), at.dtype)
    out[ys, xs] = at
    return out


def sample_texture(tex: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a (Ht, Wt, C) texture at UVs (..., 2) -> (..., C), border clamped.

    A float32 texture is looked up in float32 by OpenCV's `remap` (the same weights, border
    replicated, which is the clamp; coordinates rounded to float32, so within 1e-5 of the
    float64 lookup): 0.06 ms against 0.45 for a service overlay's 5000 pixels (this CPU).
    Any other texture is looked up in float64 here, torch's `grid_sample` to the last bit."""
    height, width = tex.shape[:2]
    # Continuous texel coordinates with centres at +0.5 (handtex.uv.uv_to_texel), minus 0.5 to
    # index texel centres, clamped like grid_sample's border padding.
    x = uv[..., 0] * width - 0.5
    y = (1.0 - uv[..., 1]) * height - 0.5
    if tex.dtype == np.float32 and tex.ndim == 3:
        return _remap(tex, x, y)
    x, y = np.clip(x, 0, width - 1), np.clip(y, 0, height - 1)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    x1, y1 = np.minimum(x0 + 1, width - 1), np.minimum(y0 + 1, height - 1)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    flat = tex.reshape(height * width, *tex.shape[2:])  # 1-D gathers: faster than 2-D
    row0, row1 = y0 * width, y1 * width
    top = flat[row0 + x0] * (1 - fx) + flat[row0 + x1] * fx
    bottom = flat[row1 + x0] * (1 - fx) + flat[row1 + x1] * fx
    return top * (1 - fy) + bottom * fy


REMAP_COLUMNS = 4096  # OpenCV's remap takes maps of fewer than 32767 columns (and rows)


def _remap(tex: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(Ht, Wt, C) float32 at texel coordinates x, y (...) -> (..., C) float32 (cv2.remap)."""
    import cv2

    shape, count = x.shape, x.size
    rows = max(1, -(-count // REMAP_COLUMNS))
    maps = np.zeros((2, rows * REMAP_COLUMNS), np.float32)
    maps[0, :count], maps[1, :count] = x.reshape(-1), y.reshape(-1)
    maps = maps.reshape(2, rows, REMAP_COLUMNS)
    out = cv2.remap(tex, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(rows * REMAP_COLUMNS, tex.shape[2])[:count].reshape(*shape, tex.shape[2])


def render_textured(
    verts_cam: np.ndarray,
    faces: np.ndarray,
    intrinsics: np.ndarray,
    image_size: tuple[int, int],
    tex: np.ndarray,
    uvs: np.ndarray,
    faces_uv: np.ndarray,
    background: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Hard-edged textured render of one mesh (for overlays).

    Args:
        verts_cam: (V, 3) camera-frame vertices; faces: (F, 3); intrinsics: (3, 3);
        tex: (Ht, Wt, 3) in [0, 1]; uvs: (Vt, 2); faces_uv: (F, 3).
    Returns:
        rgb (H, W, 3) and face_id (H, W).
    """
    frags = rasterize(project(verts_cam, intrinsics), faces, image_size)
    uv = interpolate(np.asarray(uvs)[np.asarray(faces_uv)], frags.face_id, frags.bary)
    rgb = np.where(frags.mask[..., None], sample_texture(tex, uv), background)
    return rgb, frags.face_id
