"""Bilinear texture lookup by UV, on top of `grid_sample`.

Convention (handtex.uv): u right, v up, texture row = (1 - v) * H, texel centres at +0.5, so
texel (r, c) of an H x W texture is hit exactly at u = (c + .5) / W, v = 1 - (r + .5) / H.
That is `grid_sample` with align_corners=False after the change of variables
grid = (2u - 1, 1 - 2v); lookups outside [0, 1]^2 clamp to the border texels
(padding_mode="border"), exactly as `handtex.raster.sample_texture` does.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def texture(
    tex: Tensor, uv: Tensor, mask: Tensor | None = None, background: float | Tensor = 0.0
) -> Tensor:
    """Sample a texture at per-pixel UVs, differentiable in tex and uv.

    Args:
        tex: (B, C, Ht, Wt) float texture (a batch of 1 is broadcast).
        uv: (B, H, W, 2) texture coordinates.
        mask: optional (B, H, W) bool; where False the output is `background`.
        background: scalar or (C,) colour for masked-out pixels.
    Returns:
        (B, H, W, C) channels-last, ready for `antialias`.
    """
    if tex.shape[0] == 1 and uv.shape[0] > 1:
        tex = tex.expand(uv.shape[0], *tex.shape[1:])
    grid = torch.stack([2.0 * uv[..., 0] - 1.0, 1.0 - 2.0 * uv[..., 1]], dim=-1).to(tex.dtype)
    out = F.grid_sample(tex, grid, mode="bilinear", padding_mode="border", align_corners=False)
    out = out.permute(0, 2, 3, 1)
    if mask is None:
        return out
    bg = torch.as_tensor(background, dtype=out.dtype, device=out.device)
    return torch.where(mask[..., None], out, bg)
