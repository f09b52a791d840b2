"""Batched hard rasterization of screen-space triangles, CPU or GPU, float32 or float64.

Convention: `verts` are screen-space `(x_pix, y_pix, z_cam)` (see `project`), pixels x right,
y down, origin at the top-left corner, pixel centres at +0.5. A pixel is covered by a triangle
when its centre lies inside or on the triangle's edges; the nearest covering triangle wins
(depth = camera z, interpolated perspective-correctly: 1/z is linear in screen space) and exact
depth ties go to the smallest face id. Both sides of every triangle are rasterized (no backface
culling): with OpenCV's y-down image a triangle that is CCW seen from outside appears clockwise
in pixels, and rendering both windings lets the z-buffer alone decide what is seen, which is
what a closed hand mesh needs; `cull_backfaces=True` skips triangles with positive signed pixel
area (x1 - x0)(y2 - y0) - (y1 - y0)(x2 - x0), i.e. faces seen from inside, which halves the
work on a closed mesh without changing its image. Triangles with a vertex at z <= `near` are
dropped (no clipping).
The winner search runs without autograd: per-face pixel bounding boxes are cut into rows,
the three edge-function inequalities are solved on each row's centre line for the exact run
of covered pixel centres (the edge-function inside test, without visiting the box's empty
corners), and a `scatter_reduce(amax)` z-buffer picks the winner. The winners' barycentrics
and depth are then recomputed from `verts` with autograd, so gradients reach vertex positions
(but not visibility itself; `antialias` supplies the silhouette gradients).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

# Candidate (pixel, face) pairs are processed in chunks of about this many (whole faces), which
# bounds the winner search's peak memory (about 100 bytes per pair, so ~200 MB) whatever the
# image and batch size; a 224 x 224 hand batch of 16 is about 0.7 M pairs, one chunk.
DEFAULT_CHUNK = 1 << 21


@dataclass
class Fragments:
    """What `rasterize` sees at each pixel.

    Attributes:
        face_id: (B, H, W) int64 winning face, -1 for background.
        bary: (B, H, W, 3) perspective-correct barycentrics of the winner, 0 on background.
        depth: (B, H, W) camera z of the visible surface, 0 on background.
    """

    face_id: Tensor
    bary: Tensor
    depth: Tensor

    @property
    def mask(self) -> Tensor:
        """(B, H, W) bool, True where a face is visible."""
        return self.face_id >= 0


def rasterize(
    verts: Tensor,
    faces: Tensor,
    image_size: tuple[int, int],
    *,
    near: float = 1e-6,
    cull_backfaces: bool = False,
    chunk: int = DEFAULT_CHUNK,
) -> Fragments:
    """Rasterize a batch of meshes that share one topology.

    Args:
        verts: (B, V, 3) screen-space vertices (x_pix, y_pix, z_cam).
        faces: (F, 3) int vertex ids.
        image_size: (H, W) in pixels.
        near: triangles with any vertex at z <= near are not drawn.
        cull_backfaces: skip triangles seen from behind (for meshes CCW from outside).
        chunk: maximum number of (pixel, face) candidate pairs held at once.
    Returns:
        `Fragments` with (B, H, W) face ids, (B, H, W, 3) barycentrics and (B, H, W) depth.
    """
    height, width = image_size
    faces = faces.to(device=verts.device, dtype=torch.long)
    with torch.no_grad():
        face_id = visible_faces(
            verts.detach(),
            faces,
            height,
            width,
            near=near,
            cull_backfaces=cull_backfaces,
            chunk=chunk,
        )
    bary, depth = winner_bary(verts, faces, face_id)
    return Fragments(face_id=face_id, bary=bary, depth=depth)


def corners(values: Tensor, faces: Tensor) -> Tensor:
    """Per-face corner values: (B, V, C) and (F, 3) -> (B, F, 3, C)."""
    batch, channels = values.shape[0], values.shape[-1]
    return values.index_select(1, faces.reshape(-1)).view(batch, -1, 3, channels)


def edge_coefficients(verts: Tensor, faces: Tensor) -> tuple[Tensor, Tensor]:
    """Per-face affine maps from a pixel position to (l0, l1, l2, 1/z).

    l0, l1, l2 are the screen-space barycentrics of the corners and 1/z the interpolated
    inverse depth; each is `a * x + b * y + c`, so the inside test and the z-buffer cost a few
    multiply-adds per candidate pixel.

    Args:
        verts: (B, V, 3) screen-space vertices.
        faces: (F, 3) long vertex ids.
    Returns:
        coef: (B, F, 12) as (a, b, c) for l0, l1, l2, 1/z in turn.
        area: (B, F) signed doubled pixel area, negative for triangles seen from outside
            (CCW in the object frame, "clockwise" in y-down pixels).
    """
    return _edge_coefficients(corners(verts, faces))


def _edge_coefficients(tri: Tensor) -> tuple[Tensor, Tensor]:
    """`edge_coefficients` from the (B, F, 3, 3) corner positions."""
    x, y, z = tri.unbind(-1)  # each (B, F, 3)
    x0, x1, x2 = x.unbind(-1)
    y0, y1, y2 = y.unbind(-1)
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    inv_area = torch.where(area != 0, 1.0 / torch.where(area != 0, area, 1.0), 0.0)
    # Edge function of the edge opposite corner k, divided by the area, is l_k.
    a0, b0 = (y1 - y2) * inv_area, (x2 - x1) * inv_area
    c0 = (x1 * y2 - x2 * y1) * inv_area
    a1, b1 = (y2 - y0) * inv_area, (x0 - x2) * inv_area
    c1 = (x2 * y0 - x0 * y2) * inv_area
    w = 1.0 / torch.where(z != 0, z, 1.0)
    w0, w1, w2 = (w[..., 0] - w[..., 2]), (w[..., 1] - w[..., 2]), w[..., 2]
    aq, bq, cq = a0 * w0 + a1 * w1, b0 * w0 + b1 * w1, c0 * w0 + c1 * w1 + w2
    a2, b2, c2 = -(a0 + a1), -(b0 + b1), 1.0 - (c0 + c1)
    coef = torch.stack([a0, b0, c0, a1, b1, c1, a2, b2, c2, aq, bq, cq], dim=-1)
    return coef, area


def visible_faces(
    verts: Tensor,
    faces: Tensor,
    height: int,
    width: int,
    *,
    near: float = 1e-6,
    cull_backfaces: bool = False,
    chunk: int = DEFAULT_CHUNK,
) -> Tensor:
    """The non-differentiable winner search: which face is seen at each pixel.

    Args:
        verts: (B, V, 3) screen-space vertices (no autograd needed).
        faces: (F, 3) long vertex ids.
        height, width: image size.
        near, cull_backfaces, chunk: as in `rasterize`.
    Returns:
        (B, H, W) int64 face ids, -1 for background.
    """
    batch, num_faces = verts.shape[0], faces.shape[0]
    device = verts.device
    tri = corners(verts, faces)  # (B, F, 3, 3)
    coef, area = _edge_coefficients(tri)
    xy0, xy1, xy2 = tri[..., :2].unbind(2)  # each (B, F, 2)
    lo = torch.minimum(torch.minimum(xy0, xy1), xy2)
    hi = torch.maximum(torch.maximum(xy0, xy1), xy2)
    # Pixel i has its centre at i + 0.5: the covered index range is [ceil(lo - .5), floor(hi - .5)].
    first = torch.ceil(lo - 0.5).clamp(min=0)
    last = torch.floor(hi - 0.5)
    last = torch.minimum(last, last.new_tensor([width - 1, height - 1]))
    span = (last - first + 1).clamp(min=0)
    drawable = (span > 0).all(-1) & (tri[..., 2] > near).all(-1) & (area != 0)
    drawable &= torch.isfinite(coef.sum(-1))  # (an overflowing sum is as degenerate as inf)
    if cull_backfaces:
        drawable &= area < 0  # CCW from outside is negative area in y-down pixels
    flat = drawable.reshape(-1).nonzero().squeeze(1)  # global face index g = b * F + f
    table = row_bound_table(
        coef.reshape(-1, 12).index_select(0, flat),
        first.reshape(-1, 2).index_select(0, flat),
        last.reshape(-1, 2).index_select(0, flat),
    )
    rows = span[..., 1].reshape(-1).index_select(0, flat).long()
    batch_of = torch.div(flat, num_faces, rounding_mode="floor")
    low_key = _FACE_MASK - (flat - batch_of * num_faces)
    first_pixel = batch_of * (height * width) + first[..., 1].reshape(-1)[flat].long() * width

    key_bg = torch.iinfo(torch.int64).min
    best = torch.full((batch * height * width,), key_bg, dtype=torch.int64, device=device)
    # Faces -> their bounding-box rows -> the exact run of covered pixels in each row, so every
    # candidate pair is a hit and no pixel of the box outside the triangle is ever tested.
    # Chunks of whole faces bound the memory of the pixel stage.
    ends = torch.cumsum(rows * span[..., 0].reshape(-1).index_select(0, flat).long(), 0)
    total = int(ends[-1]) if len(ends) else 0
    start_face, start_pair = 0, 0
    while start_pair < total:
        stop_face = int(torch.searchsorted(ends, start_pair + chunk, right=True))
        stop_face = max(stop_face, start_face + 1)
        sl = slice(start_face, stop_face)
        _scatter_rows(best, table[sl], rows[sl], first_pixel[sl], low_key[sl], width)
        start_pair, start_face = int(ends[stop_face - 1]), stop_face
    face_id = torch.where(best == key_bg, -1, (_FACE_MASK - (best & _FACE_MASK)))
    return face_id.view(batch, height, width)


# The z-buffer keeps, per pixel, max over candidates of a packed int64 key: the float32 bit
# pattern of the inverse depth (monotonic for positive floats) in the high 32 bits and
# (2^31 - 1 - face id) in the low bits. One `scatter_reduce(amax)` then gives the nearest face
# and breaks exact depth ties towards the smallest face id (ties at float32 resolution).
_FACE_MASK = (1 << 31) - 1


def row_bound_table(coef: Tensor, first: Tensor, last: Tensor) -> Tensor:
    """Per-face constants that give each bounding-box row its covered run of pixel centres.

    On a row with centre line y, l_k = a_k x + b_k y + c_k >= 0 bounds x from below when
    a_k > 0 and from above when a_k < 0, by x = alpha_k y + beta_k (alpha = -b / a,
    beta = -c / a); the box sides are a fourth bound each way. Edges with a_k = 0 are
    horizontal, hence a top or bottom side of the box, which the row range already enforces.

    Args:
        coef: (n, 12) from `edge_coefficients`; first, last: (n, 2) box pixel index ranges.
    Returns:
        (n, 20): lower bounds (alpha, beta) x 4, upper bounds (alpha, beta) x 4, the 1/z map
        (a, b, c), and the first row's centre y.
    """
    a, b, c = coef[:, 0:9:3], coef[:, 1:9:3], coef[:, 2:9:3]  # (n, 3) per edge
    safe = torch.where(a != 0, a, 1.0)
    alpha, beta = -b / safe, -c / safe
    # A nearly horizontal edge can overflow alpha; like a horizontal one, the box bounds it.
    usable = torch.isfinite(alpha) & torch.isfinite(beta)
    lower, upper = (a > 0) & usable, (a < 0) & usable
    zero = torch.zeros_like(alpha)
    inf = torch.full_like(alpha, float("inf"))
    lo_alpha = torch.cat([torch.where(lower, alpha, zero), zero[:, :1]], 1)
    lo_beta = torch.cat([torch.where(lower, beta, -inf), first[:, :1] + 0.5], 1)
    hi_alpha = torch.cat([torch.where(upper, alpha, zero), zero[:, :1]], 1)
    hi_beta = torch.cat([torch.where(upper, beta, inf), last[:, :1] + 0.5], 1)
    return torch.cat([lo_alpha, lo_beta, hi_alpha, hi_beta, coef[:, 9:12], first[:, 1:] + 0.5], 1)


def _scatter_rows(
    best: Tensor, table: Tensor, rows: Tensor, first_pixel: Tensor, low_key: Tensor, width: int
) -> None:
    """Expand faces to rows and rows to covered pixels; fold them into the z-buffer `best`.

    table: (n, 20) from `row_bound_table`; rows, first_pixel (flat index of the box's first
    row, column 0), low_key: (n,).
    """
    device = table.device
    owner = torch.repeat_interleave(torch.arange(table.shape[0], device=device), rows)
    row_start = torch.cumsum(rows, 0) - rows
    row = torch.arange(owner.shape[0], device=device) - row_start.index_select(0, owner)
    t = table.index_select(0, owner)  # (R, 20)
    yc = t[:, 19] + row.to(t.dtype)
    lo = torch.addcmul(t[:, 4:8], t[:, 0:4], yc[:, None]).amax(1)
    hi = torch.addcmul(t[:, 12:16], t[:, 8:12], yc[:, None]).amin(1)
    px0 = torch.ceil(lo - 0.5)
    count = (torch.floor(hi - 0.5) - px0 + 1).clamp(min=0).long()
    q0 = t[:, 16] * (px0 + 0.5) + t[:, 17] * yc + t[:, 18]  # 1/z at the run's first pixel
    row_pixel = first_pixel.index_select(0, owner) + row * width + px0.long()
    row_key = low_key.index_select(0, owner)

    pix_owner = torch.repeat_interleave(torch.arange(count.shape[0], device=device), count)
    run_start = torch.cumsum(count, 0) - count
    step = torch.arange(pix_owner.shape[0], device=device) - run_start.index_select(0, pix_owner)
    inv_z = q0.index_select(0, pix_owner) + t[:, 16].index_select(0, pix_owner) * step.to(t.dtype)
    pixel = row_pixel.index_select(0, pix_owner) + step
    key = (inv_z.float().view(torch.int32).long() << 32) | row_key.index_select(0, pix_owner)
    best.scatter_reduce_(0, pixel, key, reduce="amax")


def screen_bary(tri_xy: Tensor, points: Tensor) -> Tensor:
    """Screen-space (affine) barycentrics of points w.r.t. triangles, differentiable.

    Args:
        tri_xy: (M, 3, 2) triangle corners in pixels.
        points: (M, 2) query points in pixels.
    Returns:
        (M, 3) barycentrics (sum to 1; negative outside the triangle).
    """
    # Differences to the query point first, then cross products: this keeps float32 accurate
    # at pixel coordinates in the hundreds.
    d = tri_xy - points[:, None, :]  # (M, 3, 2)
    d0, d1, d2 = d.unbind(1)
    e0 = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    e1 = d2[:, 0] * d0[:, 1] - d2[:, 1] * d0[:, 0]
    e2 = d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]
    e = torch.stack([e0, e1, e2], dim=-1)
    area = e.sum(-1, keepdim=True)
    return e / torch.where(area != 0, area, 1.0)


def perspective_coefficients(verts: Tensor, faces: Tensor) -> Tensor:
    """Per-face affine maps from a pixel position to (l0 / z0, l1 / z1, 1 / z), differentiable.

    All three are affine in screen space, so a pixel's perspective-correct barycentrics are
    b0 = (l0 / z0) / (1 / z), b1 = (l1 / z1) / (1 / z), b2 = 1 - b0 - b1, and its depth is z.

    Args:
        verts: (B, V, 3) screen-space vertices.
        faces: (F, 3) long vertex ids.
    Returns:
        (B, F, 9) as (a, b, c) triples of `a * x + b * y + c`.
    """
    tri = corners(verts, faces)  # (B, F, 3, 3)
    coef, _ = _edge_coefficients(tri)
    z = tri[..., 2]  # (B, F, 3)
    w = 1.0 / torch.where(z != 0, z, 1.0)
    lam0, lam1, inv_z = coef[..., 0:3], coef[..., 3:6], coef[..., 9:12]
    return torch.cat([lam0 * w[..., 0:1], lam1 * w[..., 1:2], inv_z], dim=-1)


def winner_bary(verts: Tensor, faces: Tensor, face_id: Tensor) -> tuple[Tensor, Tensor]:
    """Perspective-correct barycentrics and depth of the given per-pixel faces, with autograd.

    Args:
        verts: (B, V, 3) screen-space vertices.
        faces: (F, 3) long vertex ids.
        face_id: (B, H, W) face per pixel, -1 for background.
    Returns:
        bary: (B, H, W, 3), 0 on background.
        depth: (B, H, W) camera z, 0 on background.
    """
    batch, height, width = face_id.shape
    num_faces = faces.shape[0]
    pix = (face_id >= 0).reshape(-1).nonzero().squeeze(1)
    b = torch.div(pix, height * width, rounding_mode="floor")
    rem = pix - b * (height * width)
    py = torch.div(rem, width, rounding_mode="floor")
    xc = (rem - py * width).to(verts.dtype) + 0.5
    yc = py.to(verts.dtype) + 0.5
    coef = perspective_coefficients(verts, faces).reshape(-1, 9)
    c = coef.index_select(0, b * num_faces + face_id.reshape(-1)[pix])  # (M, 9)
    abc = c.view(-1, 3, 3)
    lin = abc[..., 0] * xc[:, None] + abc[..., 1] * yc[:, None] + abc[..., 2]  # (M, 3)
    inv_depth = lin[:, 2:3]
    b01 = lin[:, :2] / inv_depth
    bary_fg = torch.cat([b01, 1.0 - b01.sum(-1, keepdim=True)], dim=-1)
    n = batch * height * width
    bary = verts.new_zeros(n, 3).index_put((pix,), bary_fg)
    depth = verts.new_zeros(n).index_put((pix,), 1.0 / inv_depth.squeeze(-1))
    return bary.view(batch, height, width, 3), depth.view(batch, height, width)
