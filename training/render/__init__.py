"""Differentiable rendering in plain torch (CPU or GPU), as nvdiffrast's four primitives.

`rasterize` (hard visibility, perspective-correct barycentrics with autograd), `interpolate`
(vertex or face-corner attributes), `texture` (bilinear UV lookup, u right, v up,
row = (1 - v) H) and `antialias` (analytic silhouette blending, the soft edge that gives
boundary gradients) each take and return plain tensors; `project` maps OpenCV camera-frame
vertices to the screen space (x_pix, y_pix, z_cam) they all share. Images from the primitives
are channels-last (B, H, W, C); the composed renderers below return (B, C, H, W).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from training.render.antialias import antialias, edge_neighbours, silhouette_edges
from training.render.back_project import UVSamples, back_project
from training.render.interpolate import interpolate
from training.render.project import project
from training.render.rasterize import Fragments, rasterize
from training.render.texture import texture

__all__ = [
    "Fragments",
    "Render",
    "UVSamples",
    "antialias",
    "back_project",
    "edge_neighbours",
    "interpolate",
    "project",
    "rasterize",
    "render_silhouette",
    "render_textured",
    "silhouette_edges",
    "texture",
]


@dataclass
class Render:
    """A rendered batch.

    Attributes:
        rgb: (B, 3, H, W) colour, composited over the background.
        alpha: (B, 1, H, W) coverage in [0, 1] (antialiased where enabled).
        face_id: (B, H, W) long visible face, -1 for background.
    """

    rgb: Tensor
    alpha: Tensor
    face_id: Tensor


def render_textured(
    verts_cam: Tensor,
    faces: Tensor,
    intrinsics: Tensor,
    image_size: tuple[int, int],
    tex: Tensor,
    uvs: Tensor,
    faces_uv: Tensor,
    *,
    background: float | Tensor = 0.0,
    soft_edges: bool = True,
    cull_backfaces: bool = False,
    neighbours: Tensor | None = None,
) -> Render:
    """Render textured meshes.

    Args:
        verts_cam: (B, V, 3) vertices in the OpenCV camera frame.
        faces: (F, 3) vertex ids. intrinsics: (B, 3, 3) or (3, 3).
        image_size: (H, W). tex: (B, 3, Ht, Wt) or (1, 3, Ht, Wt) in [0, 1].
        uvs: (Vt, 2) UV points; faces_uv: (F, 3) ids into `uvs` per face corner.
        background: scalar or (3,) colour behind the mesh.
        soft_edges: antialias silhouettes (needed for boundary gradients).
        cull_backfaces: see `rasterize` (faster, same image for a closed mesh).
        neighbours: optional cached `edge_neighbours(faces)`.
    Returns:
        `Render` with (B, 3, H, W) rgb and (B, 1, H, W) alpha.
    """
    screen = project(verts_cam, intrinsics)
    frags = rasterize(screen, faces, image_size, cull_backfaces=cull_backfaces)
    uv_corners = uvs.to(verts_cam)[faces_uv.to(verts_cam.device, torch.long)][None]  # (1,F,3,2)
    uv = interpolate(uv_corners, frags.face_id, frags.bary)
    rgba = torch.cat(
        [
            texture(tex.to(verts_cam), uv, frags.mask, background),
            frags.mask[..., None].to(verts_cam.dtype),
        ],
        dim=-1,
    )
    if soft_edges:
        rgba = antialias(rgba, frags.face_id, frags.depth, screen, faces, neighbours)
    rgba = rgba.permute(0, 3, 1, 2)
    return Render(rgb=rgba[:, :3], alpha=rgba[:, 3:], face_id=frags.face_id)


def render_silhouette(
    verts_cam: Tensor,
    faces: Tensor,
    intrinsics: Tensor,
    image_size: tuple[int, int],
    *,
    cull_backfaces: bool = False,
    neighbours: Tensor | None = None,
) -> Tensor:
    """Antialiased coverage, differentiable in the vertices through the silhouette edges.

    Args:
        verts_cam: (B, V, 3) camera-frame vertices; faces: (F, 3); intrinsics: (B|1, 3, 3).
        cull_backfaces, neighbours: as in `render_textured`.
    Returns:
        (B, 1, H, W) alpha in [0, 1].
    """
    screen = project(verts_cam, intrinsics)
    frags = rasterize(screen, faces, image_size, cull_backfaces=cull_backfaces)
    mask = frags.mask[..., None].to(verts_cam.dtype)
    alpha = antialias(mask, frags.face_id, frags.depth, screen, faces, neighbours)
    return alpha.permute(0, 3, 1, 2)
