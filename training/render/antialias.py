"""Analytic antialiasing of silhouette edges (nvdiffrast's `antialias`), the renderer's soft edge.

Hard rasterization makes the image a step function of the vertices, so a photometric or
silhouette loss gets no gradient that moves the boundary. Following Laine et al. 2020
("Modular primitives for high-performance differentiable rendering"), every horizontally or
vertically adjacent pixel pair with different face ids is examined: if the nearer pixel's
triangle has a *silhouette* edge (an open edge, or one whose neighbouring triangle folds
back behind it in screen space) crossing the segment between the two pixel centres at
fraction t from the near centre, the colours are blended by the footprint that edge cuts:
the far pixel takes (t - 1/2) of the near colour when t > 1/2, else the near pixel takes
(1/2 - t) of the far colour. t is an affine function of the edge's screen positions, so
gradients flow to the vertices (and to the colours); pairs whose crossing edge is interior
to the surface are left alone. Conventions as in `rasterize` (pixel centres at +0.5).
"""

from __future__ import annotations

import torch
from torch import Tensor

from training.render.rasterize import corners, screen_bary


def edge_neighbours(faces: Tensor) -> Tensor:
    """Triangle adjacency across each edge, needed to tell silhouette edges from inner ones.

    Edge k of face f joins corners (k + 1) % 3 and (k + 2) % 3, i.e. it is opposite corner k.

    Args:
        faces: (F, 3) long vertex ids.
    Returns:
        (F, 3, 2) long: [..., 0] the face across edge k (-1 on an open edge), [..., 1] that
        face's vertex opposite the shared edge (-1 on an open edge). Non-manifold edges keep
        one of their neighbours.
    """
    faces = faces.long()
    num_faces = faces.shape[0]
    k = torch.arange(3, device=faces.device)
    a, b = faces[:, (k + 1) % 3], faces[:, (k + 2) % 3]
    key = (torch.minimum(a, b) * (int(faces.max()) + 1) + torch.maximum(a, b)).reshape(-1)
    order = torch.argsort(key)
    same = (key[order][1:] == key[order][:-1]).nonzero().squeeze(1)
    h1, h2 = order[same], order[same + 1]  # half-edge id h = 3 f + k
    out = torch.full((3 * num_faces, 2), -1, dtype=torch.long, device=faces.device)
    flat = faces.reshape(-1)  # flat[h] = the vertex opposite half-edge h
    out[h1, 0], out[h1, 1] = torch.div(h2, 3, rounding_mode="floor"), flat[h2]
    out[h2, 0], out[h2, 1] = torch.div(h1, 3, rounding_mode="floor"), flat[h1]
    return out.view(num_faces, 3, 2)


def silhouette_edges(verts: Tensor, faces: Tensor, neighbours: Tensor) -> Tensor:
    """Which face edges are silhouettes in screen space.

    An edge is a silhouette when it is open, or when the face's opposite vertex and the
    neighbour's opposite vertex lie on the same side of it in the image (the surface folds
    over it, so the two triangles face the camera differently).

    Args:
        verts: (B, V, 3) screen-space vertices.
        faces: (F, 3) long vertex ids.
        neighbours: (F, 3, 2) from `edge_neighbours`.
    Returns:
        (B, F, 3) bool.
    """
    xy = verts[..., :2]
    tri = corners(xy, faces)  # (B, F, 3, 2)
    k = torch.arange(3, device=verts.device)
    p, q, o = tri[:, :, (k + 1) % 3], tri[:, :, (k + 2) % 3], tri  # each (B, F, 3, 2)
    w = xy.index_select(1, neighbours[..., 1].clamp(min=0).reshape(-1)).view_as(tri)
    edge = q - p

    def side(x: Tensor) -> Tensor:
        d = x - p
        return edge[..., 0] * d[..., 1] - edge[..., 1] * d[..., 0]

    return (neighbours[..., 0] < 0) | (side(o) * side(w) >= 0)


def antialias(
    color: Tensor,
    face_id: Tensor,
    depth: Tensor,
    verts: Tensor,
    faces: Tensor,
    neighbours: Tensor | None = None,
) -> Tensor:
    """Blend colours across silhouette edges; differentiable in colour and vertex positions.

    Args:
        color: (B, H, W, C) shaded image (e.g. from `texture`, or the float mask).
        face_id: (B, H, W) long from `rasterize`, -1 for background.
        depth: (B, H, W) from `rasterize` (decides which pixel of a pair is in front).
        verts: (B, V, 3) the screen-space vertices given to `rasterize`.
        faces: (F, 3) vertex ids.
        neighbours: (F, 3, 2) from `edge_neighbours(faces)`; computed if None (pass it in a
            training loop to skip the sort).
    Returns:
        (B, H, W, C) antialiased colour.
    """
    batch, height, width, channels = color.shape
    faces = faces.to(device=verts.device, dtype=torch.long)
    num_faces = faces.shape[0]
    if neighbours is None:
        neighbours = edge_neighbours(faces)
    neighbours = neighbours.to(verts.device)
    with torch.no_grad():
        front, back, face, edge = _silhouette_pairs(
            face_id, depth, verts.detach(), faces, neighbours
        )
    # Differentiable part, on the few surviving pairs only.
    b = torch.div(front, height * width, rounding_mode="floor")
    tri_xy = corners(verts[..., :2], faces).reshape(-1, 3, 2)[b * num_faces + face]
    lam_front = screen_bary(tri_xy, _centre(front, height, width, verts.dtype))
    lam_back = screen_bary(tri_xy, _centre(back, height, width, verts.dtype))
    l_f = lam_front.gather(1, edge[:, None]).squeeze(1)
    l_b = lam_back.gather(1, edge[:, None]).squeeze(1)
    t = (l_f / (l_f - l_b)).clamp(0.0, 1.0)  # where the edge crosses, from the front centre
    flat = color.reshape(-1, channels)
    c_front, c_back = flat[front], flat[back]
    spill = t >= 0.5
    weight = torch.where(spill, t - 0.5, 0.5 - t)[:, None]
    target = torch.where(spill, back, front)
    delta = weight * torch.where(spill[:, None], c_front - c_back, c_back - c_front)
    return flat.index_add(0, target, delta.to(flat.dtype)).view_as(color)


def _centre(pixel: Tensor, height: int, width: int, dtype: torch.dtype) -> Tensor:
    """Flat pixel index (b * H * W + y * W + x) -> (M, 2) pixel-centre coordinates."""
    rem = pixel % (height * width)
    y = torch.div(rem, width, rounding_mode="floor")
    return torch.stack([rem - y * width, y], dim=-1).to(dtype) + 0.5


def _silhouette_pairs(
    face_id: Tensor, depth: Tensor, verts: Tensor, faces: Tensor, neighbours: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Adjacent pixel pairs whose front triangle's silhouette edge separates them.

    Returns (M,) tensors: front and back flat pixel indices, the front face id, and the index k
    of the crossing edge of that face.
    """
    batch, height, width = face_id.shape
    num_faces = faces.shape[0]
    fid = face_id.reshape(-1)
    # Cheap dense filter first: inside a dense mesh almost every pixel pair straddles two
    # faces, but only pairs touching a face with a silhouette edge can need blending.
    sil = silhouette_edges(verts, faces, neighbours).reshape(-1, 3)  # (B F, 3)
    offset = (torch.arange(batch, device=fid.device) * num_faces).view(batch, 1, 1)
    g_all = torch.where(face_id >= 0, face_id + offset, 0).reshape(-1)
    near_sil = (sil.any(-1).index_select(0, g_all) & (fid >= 0)).view(batch, height, width)
    horizontal = face_id[:, :, :-1] != face_id[:, :, 1:]
    horizontal &= near_sil[:, :, :-1] | near_sil[:, :, 1:]
    vertical = face_id[:, :-1] != face_id[:, 1:]
    vertical &= near_sil[:, :-1] | near_sil[:, 1:]
    h = horizontal.reshape(-1).nonzero().squeeze(1)  # index into (B H, W - 1)
    row = torch.div(h, width - 1, rounding_mode="floor")
    p_h = row * width + (h - row * (width - 1))
    v = vertical.reshape(-1).nonzero().squeeze(1)  # index into (B, H - 1, W)
    b_v = torch.div(v, (height - 1) * width, rounding_mode="floor")
    p_v = v + b_v * width
    p = torch.cat([p_h, p_v])
    q = torch.cat([p_h + 1, p_v + width])
    fp, fq = fid.index_select(0, p), fid.index_select(0, q)
    dep = depth.reshape(-1)
    p_front = (fp >= 0) & ((fq < 0) | (dep.index_select(0, p) <= dep.index_select(0, q)))
    front, back = torch.where(p_front, p, q), torch.where(p_front, q, p)
    face = torch.where(p_front, fp, fq)
    g = torch.div(front, height * width, rounding_mode="floor") * num_faces + face
    keep = sil.index_select(0, g).any(-1).nonzero().squeeze(1)
    front, back, face, g = front[keep], back[keep], face[keep], g[keep]
    tri_xy = corners(verts[..., :2], faces).reshape(-1, 3, 2)[g]
    lam_front = screen_bary(tri_xy, _centre(front, height, width, verts.dtype))
    lam_back = screen_bary(tri_xy, _centre(back, height, width, verts.dtype))
    # The segment leaves the triangle through the edge whose barycentric hits 0 first.
    leaving = lam_back < 0
    s = torch.where(leaving, lam_front / (lam_front - lam_back).clamp(min=1e-30), 2.0)
    s, edge = s.min(-1)
    ok = leaving.any(-1) & sil[g].gather(1, edge[:, None]).squeeze(1)
    keep = ok.nonzero().squeeze(1)
    return front[keep], back[keep], face[keep], edge[keep]
