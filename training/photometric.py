"""L_tex, the texture path (paper sec. 3.2): image vs the predicted mesh rendered with the
completer's texture of what that same prediction sees.

    S   = back_project(I, M_hat, c_hat)        (detached: the texture is a function of the
                                                observation, not a path for gradients)
    T   = completer(S)                         (B, 3, 224, 224)
    I^  = render(M_hat, c_hat, T) over I       (antialiased silhouettes)
    L   = sum_p R_p |I^_p - I_p| / (3 sum_p R_p)

Region R (the choice the paper leaves open): the predicted hand's antialiased coverage,
dilated by one pixel so that the pixels the soft edges spill onto count too. The rendering is
composited over the observed image itself, so outside the mesh the residual is exactly zero
and only the hand hypothesis is judged; the loss is a mean over R (not a sum), so a smaller
mesh earns no discount per pixel. No ground-truth mask is needed, so it works on any image.
Gradients reach the mesh (vertices, and the camera unless `finetune` detaches it, see
`predicted_camera_vertices`) through the texture lookup and the silhouette blending; with a
trainable completer (H&M, H&M*) they also reach the completer through T.
The camera is the regressor's crop camera (f = FOCAL_LENGTH, principal point at the centre);
`texture_loss` takes any camera-frame vertices and intrinsics, e.g. the ground truth's.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from handtex.assets import HandAsset
from handtex.camera import FOCAL_LENGTH, intrinsics
from training.render import (
    antialias,
    back_project,
    edge_neighbours,
    interpolate,
    project,
    rasterize,
    texture,
)


@dataclass
class TextureLoss:
    """Result: loss (), rendering (B, 3, H, W) composited over the image, region (B, 1, H, W),
    samples_used (B,) back-projected samples fed to the completer."""

    loss: Tensor
    rendering: Tensor
    region: Tensor
    samples_used: Tensor


class MeshTopology(torch.nn.Module):
    """Faces, UVs and silhouette-edge neighbours of an asset, as buffers (computed once)."""

    def __init__(self, asset: HandAsset) -> None:
        super().__init__()
        self.register_buffer("faces", torch.as_tensor(asset.faces, dtype=torch.long))
        self.register_buffer("uvs", torch.as_tensor(asset.uvs, dtype=torch.float32))
        self.register_buffer("faces_uv", torch.as_tensor(asset.faces_uv, dtype=torch.long))
        self.register_buffer("neighbours", edge_neighbours(self.faces))


def crop_intrinsics(crop_size: int, device=None) -> Tensor:
    """(3, 3) the regressor's crop camera."""
    k = intrinsics(FOCAL_LENGTH, (crop_size / 2.0, crop_size / 2.0))
    return torch.as_tensor(k, dtype=torch.float32, device=device)


def subsample(
    uv: Tensor,
    rgb: Tensor,
    valid: Tensor,
    max_samples: int,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """At most `max_samples` valid samples per row, drawn uniformly (the completer's cost grows
    with L; it was warmed up on 150-6000). uv (B, L, 2), rgb (B, L, 3), valid (B, L)."""
    if max_samples <= 0 or uv.shape[1] <= max_samples:
        return uv, rgb, valid
    keys = torch.rand(valid.shape, generator=generator, device=valid.device)
    keys = keys.masked_fill(~valid, 2.0)  # invalid ones sort last
    idx = keys.argsort(1)[:, :max_samples]
    take = lambda t: t.gather(1, idx[..., None].expand(-1, -1, t.shape[-1]))  # noqa: E731
    return take(uv), take(rgb), valid.gather(1, idx)


def render_over(
    image: Tensor,
    verts_cam: Tensor,
    k: Tensor,
    tex: Tensor,
    mesh: MeshTopology,
    soft_edges: bool = True,
) -> tuple[Tensor, Tensor]:
    """Textured mesh composited over `image` (B, 3, H, W) -> (rendering (B, 3, H, W),
    coverage (B, 1, H, W)); antialiased so silhouettes carry gradients."""
    b, _, h, w = image.shape
    screen = project(verts_cam, k)
    frags = rasterize(screen, mesh.faces, (h, w))
    uv_corners = mesh.uvs[mesh.faces_uv][None]
    uv = interpolate(uv_corners, frags.face_id, frags.bary)
    colour = texture(tex, uv)
    behind = image.permute(0, 2, 3, 1)
    rgba = torch.cat(
        [
            torch.where(frags.mask[..., None], colour, behind),
            frags.mask[..., None].to(colour.dtype),
        ],
        -1,
    )
    if soft_edges:
        rgba = antialias(rgba, frags.face_id, frags.depth, screen, mesh.faces, mesh.neighbours)
    rgba = rgba.permute(0, 3, 1, 2)
    return rgba[:, :3], rgba[:, 3:]


def texture_loss(
    image: Tensor,
    verts_cam: Tensor,
    k: Tensor,
    completer: torch.nn.Module,
    mesh: MeshTopology,
    *,
    max_samples: int = 4000,
    erode: int = 1,
    soft_edges: bool = True,
    generator: torch.Generator | None = None,
) -> TextureLoss:
    """L_tex (module docstring).

    Args:
        image: (B, H, W, 3) uint8 or (B, 3, H, W) float in [0, 1].
        verts_cam: (B, V, 3) camera-frame vertices (predicted: vertices + cam_t).
        k: (B, 3, 3) or (3, 3) intrinsics of the image.
        completer: (uv, rgb, valid) -> (B, 3, 224, 224); frozen or trainable, caller's choice.
        max_samples: cap on the completer's input samples (`subsample`); 0 = all.
        erode: back-project only pixels this far inside the silhouette (mixed edge pixels).
    """
    if image.dtype == torch.uint8:
        image = image.permute(0, 3, 1, 2).float() / 255.0
    with torch.no_grad():
        s = back_project(
            image, verts_cam.detach(), mesh.faces, k, mesh.uvs, mesh.faces_uv, erode=erode
        )
        uv, rgb, valid = subsample(s.uv, s.rgb, s.valid, max_samples, generator)
    tex = completer(uv, rgb, valid)
    rendering, alpha = render_over(image, verts_cam, k, tex, mesh, soft_edges)
    # one-pixel dilation of the coverage: the soft edge also writes just outside it
    region = F.max_pool2d(alpha.detach(), 3, stride=1, padding=1)
    err = (rendering - image).abs().sum(1, keepdim=True)
    loss = (region * err).sum() / (3 * region.sum()).clamp_min(1.0)
    return TextureLoss(loss=loss, rendering=rendering, region=region, samples_used=valid.sum(1))


def predicted_camera_vertices(out, camera_grad: bool = True) -> Tensor:
    """(B, V, 3) a `RegressorOutput`'s mesh in the crop camera: vertices + cam_t.

    camera_grad=False detaches cam_t, so a loss on the result moves pose and shape only. L_tex
    wants that: it has a trivial minimum at zero coverage (the camera shrinks the hand to a dot
    or moves it off the crop, leaving an empty region), which weak keypoint terms do not rule
    out; we measured exactly that collapse with a camera-trainable L_tex on a weak base
    (bench/results/finetune.md)."""
    return out.vertices + (out.cam_t if camera_grad else out.cam_t.detach())[:, None]
