"""Pinhole projection of camera-frame vertices to screen space, the rasterizer's input.

Convention: OpenCV camera frame (x right, y down, z forward, metres) and pixel coordinates
x right, y down, origin at the top-left image corner, pixel centres at +0.5, so that
x_pix = fx * X / Z + cx and y_pix = fy * Y / Z + cy. The output keeps the camera depth Z as
the third coordinate, which is what `rasterize` interpolates (perspective-correctly).
"""

from __future__ import annotations

import torch
from torch import Tensor


def project(verts_cam: Tensor, intrinsics: Tensor) -> Tensor:
    """Camera-frame points to (x_pix, y_pix, z_cam).

    Args:
        verts_cam: (B, V, 3) points in the OpenCV camera frame.
        intrinsics: (B, 3, 3), (1, 3, 3) or (3, 3) pinhole matrices K (skew allowed).
    Returns:
        (B, V, 3) screen-space vertices.
    """
    k = intrinsics.to(verts_cam)
    if k.dim() == 2 or k.shape[0] == 1:
        k = k.reshape(3, 3).expand(verts_cam.shape[0], 3, 3)
    hom = torch.einsum("bij,bvj->bvi", k, verts_cam)  # (B, V, 3) = (z x_pix, z y_pix, z)
    z = verts_cam[..., 2:3]
    return torch.cat([hom[..., :2] / z, z], dim=-1)
