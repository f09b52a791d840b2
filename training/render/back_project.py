"""Back-projection P(I, M, c): the image colours a posed mesh sees, as a set of UV samples.

Rasterize the mesh in the image's camera, and give every visible pixel one sample: its
(u, v) interpolated from the per-corner UVs and the image colour at the pixel centre (which is
the pixel value itself). Conventions as in `training.render` (pixel centres at +0.5; u right,
v up). Batched images have different sample counts, so samples are padded to the largest
count, in row-major pixel order, with a validity mask; `handtex.back_project` is the numpy
twin used by the service.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from training.render.interpolate import interpolate
from training.render.project import project
from training.render.rasterize import rasterize


@dataclass
class UVSamples:
    """Padded per-image sample sets.

    Attributes:
        uv: (B, L, 2) texture coordinates, 0 where invalid.
        rgb: (B, L, 3) image colours, 0 where invalid.
        pixel: (B, L, 2) (x, y) pixel-centre coordinates, 0 where invalid.
        valid: (B, L) bool, True for real samples (a prefix of each row).
    """

    uv: Tensor
    rgb: Tensor
    pixel: Tensor
    valid: Tensor


def visible_mask(face_id: Tensor, erode: int = 0) -> Tensor:
    """(B, H, W) pixels to sample: visible, and more than `erode` pixels (Chebyshev distance)
    from any background pixel, since silhouette pixels mix the hand with what is behind it.
    Outside the image counts as foreground (a crop border is not a silhouette)."""
    mask = face_id >= 0
    if erode <= 0:
        return mask
    background = (~mask)[:, None].float()
    near = F.max_pool2d(background, 2 * erode + 1, stride=1, padding=erode)[:, 0] > 0
    return mask & ~near


def back_project(
    image: Tensor,
    verts_cam: Tensor,
    faces: Tensor,
    intrinsics: Tensor,
    uvs: Tensor,
    faces_uv: Tensor,
    *,
    erode: int = 0,
) -> UVSamples:
    """Sample the image colour under every visible pixel of the posed mesh.

    Args:
        image: (B, 3, H, W) float RGB.
        verts_cam: (B, V, 3) vertices in the image's OpenCV camera frame.
        faces: (F, 3) vertex ids; intrinsics: (B, 3, 3) or (3, 3).
        uvs: (Vt, 2) UV points; faces_uv: (F, 3) per-corner ids into `uvs`.
        erode: drop pixels within this many pixels of the silhouette.
    Returns:
        `UVSamples`, padded to the largest per-image sample count L.
    """
    batch, channels, height, width = image.shape
    frags = rasterize(project(verts_cam, intrinsics), faces, (height, width))
    uv_corners = uvs.to(verts_cam)[faces_uv.to(verts_cam.device, torch.long)][None]
    uv = interpolate(uv_corners, frags.face_id, frags.bary)  # (B, H, W, 2)
    mask = visible_mask(frags.face_id, erode).reshape(batch, -1)
    b, pix = mask.nonzero().unbind(1)  # sorted by image, then row-major pixel
    counts = mask.sum(1)
    slot = torch.arange(b.shape[0], device=b.device) - (torch.cumsum(counts, 0) - counts)[b]
    length = int(counts.max()) if batch else 0

    def pad(values: Tensor) -> Tensor:
        out = values.new_zeros(batch, length, values.shape[-1])
        return out.index_put((b, slot), values)

    colours = image.permute(0, 2, 3, 1).reshape(batch, -1, channels)[b, pix]
    centre = torch.stack([pix % width, torch.div(pix, width, rounding_mode="floor")], -1)
    valid = torch.zeros(batch, length, dtype=torch.bool, device=b.device)
    valid[b, slot] = True
    return UVSamples(
        uv=pad(uv.reshape(batch, -1, 2)[b, pix]),
        rgb=pad(colours),
        pixel=pad(centre.to(uv.dtype) + 0.5),
        valid=valid,
    )
