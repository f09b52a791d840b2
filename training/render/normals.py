"""Vertex normals of triangle meshes, for shading (outward for CCW-from-outside faces)."""

from __future__ import annotations

import torch
from torch import Tensor


def vertex_normals(verts: Tensor, faces: Tensor) -> Tensor:
    """Area-weighted unit vertex normals.

    Args:
        verts: (B, V, 3); faces: (F, 3) long.
    Returns:
        (B, V, 3).
    """
    tri = verts[:, faces]  # (B, F, 3, 3)
    face_normals = torch.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)
    out = torch.zeros_like(verts)
    for k in range(3):  # the cross product's length is twice the area: area weighting for free
        out.index_add_(1, faces[:, k], face_normals)
    return torch.nn.functional.normalize(out, dim=-1)
