"""Interpolate vertex or face-corner attributes over the rasterized pixels.

Convention: barycentrics come from `rasterize` (perspective-correct, corners in the face's
order); background pixels (face id -1) get 0. Per-corner attributes `(B, F, 3, C)` carry
values that differ between faces sharing a vertex, such as UVs across a seam (`faces_uv`).
"""

from __future__ import annotations

import torch
from torch import Tensor

from training.render.rasterize import corners


def interpolate(attr: Tensor, face_id: Tensor, bary: Tensor, faces: Tensor | None = None) -> Tensor:
    """Barycentric interpolation of attributes at every pixel, differentiable in attr and bary.

    Args:
        attr: (B, V, C) per-vertex attributes (needs `faces`) or (B, F, 3, C) per face corner;
            a leading batch of 1 is broadcast over the B images.
        face_id: (B, H, W) long face per pixel, -1 for background.
        bary: (B, H, W, 3) barycentrics.
        faces: (F, 3) vertex ids, for per-vertex attributes.
    Returns:
        (B, H, W, C), 0 on background.
    """
    batch, height, width = face_id.shape
    if attr.dim() == 3:
        if faces is None:
            raise ValueError("per-vertex attributes (B, V, C) need `faces`")
        attr = corners(attr, faces.to(attr.device, torch.long))  # (B, F, 3, C)
    elif attr.dim() != 4:
        raise ValueError(f"attr must be (B, V, C) or (B, F, 3, C), got {tuple(attr.shape)}")
    num_faces, channels = attr.shape[1], attr.shape[-1]
    pix = (face_id >= 0).reshape(-1).nonzero().squeeze(1)
    face = face_id.reshape(-1).index_select(0, pix)
    if attr.shape[0] > 1:
        face = face + torch.div(pix, height * width, rounding_mode="floor") * num_faces
    corner_values = attr.reshape(-1, 3, channels).index_select(0, face)  # (M, 3, C)
    weights = bary.reshape(-1, 3).index_select(0, pix).to(attr.dtype)
    values = (weights[..., None] * corner_values).sum(1)
    out = attr.new_zeros(batch * height * width, channels).index_put((pix,), values)
    return out.view(batch, height, width, channels)
