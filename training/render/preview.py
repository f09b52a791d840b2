"""`python -m training.render.preview`: a hand asset in several poses, checker-textured, shaded.

For people to look at an asset: the checker shows the UV layout (seams, stretch),
the shading shows the geometry and the skinning. Palm views on the top row, the
back of the hand below. It lives in `training` because it poses and renders the asset
with the torch hand layer and renderer (`handtex` never imports `training`).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from handtex.assets.format import DEFAULT_ASSET, HandAsset, load_asset

log = logging.getLogger(__name__)

# Named poses as anatomical angles (flexion of MCP, PIP, DIP per finger; see pose_prior).
POSES = ("flat", "spread", "fist", "point", "pinch", "random")
IMAGE_SIZE = 256
FOCAL = 520.0
DEPTH = 0.5  # metres: a ~20 cm hand fills about 200 px


def checker_texture(asset: HandAsset, cells: int = 12) -> np.ndarray:
    """(224, 224, 3) float checker of two colour families, black outside the UV mask."""
    size = asset.uv_mask.shape[0]
    r, c = np.indices((size, size)) * cells // size
    odd = (r + c) % 2 == 1
    hue = (c * 37 + r * 11) % cells / cells  # a slow colour drift, to tell cells apart
    light = np.stack([0.95 - 0.3 * hue, np.full_like(hue, 0.85), 0.55 + 0.4 * hue], -1)
    dark = light * 0.35
    tex = np.where(odd[..., None], light, dark)
    return (tex * asset.uv_mask[..., None]).astype(np.float32)


def named_angles(name: str, prior, rng: np.random.Generator) -> np.ndarray:
    """Anatomical angles (15, 3) for a named pose."""
    hi = prior.limits[..., 1]
    ang = np.zeros((15, 3))
    fingers = [0, 1, 2, 3]  # index, middle, pinky, ring blocks (MANO order)
    if name == "spread":
        # Abduction > 0 turns a finger towards the little finger's side (about +y).
        ang[0, 1], ang[9, 1], ang[6, 1] = -0.35, 0.25, 0.45  # index, ring, pinky MCPs
        ang[12, 1] = hi[12, 1]
    elif name == "fist":
        for k in fingers:
            ang[3 * k : 3 * k + 3, 0] = hi[3 * k : 3 * k + 3, 0] * 0.9
        ang[12:15, 0] = hi[12:15, 0] * 0.6
    elif name == "point":
        for k in fingers[1:]:
            ang[3 * k : 3 * k + 3, 0] = hi[3 * k : 3 * k + 3, 0] * 0.9
        ang[12:15, 0] = hi[12:15, 0] * 0.5
    elif name == "pinch":
        ang[0:3, 0] = hi[0:3, 0] * [0.45, 0.5, 0.3]
        for k in fingers[1:]:
            ang[3 * k : 3 * k + 3, 0] = hi[3 * k : 3 * k + 3, 0] * 0.25
        ang[12, 1], ang[12:15, 0] = hi[12, 1] * 0.8, hi[12:15, 0] * [0.6, 0.4, 0.3]
    elif name == "random":
        ang = prior.sample_angles(rng)
    return ang


def render_preview(asset: HandAsset, seed: int = 0) -> np.ndarray:
    """(2 * 256, len(POSES) * 256, 3) uint8 contact sheet."""
    import torch
    from scipy.spatial.transform import Rotation

    from handtex.pose_prior import PosePrior
    from training.hand import HandLayer
    from training.render import interpolate, project, rasterize, texture
    from training.render.normals import vertex_normals

    prior = PosePrior.from_asset(asset)
    rng = np.random.default_rng(seed)
    layer = HandLayer(asset)
    poses = np.stack([prior.angles_to_axis_angle(named_angles(n, prior, rng)) for n in POSES])
    # Palm to the camera, fingers up (x -> -y, palm +y -> -z); the back view turns it around.
    palm_view = Rotation.from_matrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float))
    back_view = Rotation.from_rotvec([0, np.pi, 0]) * palm_view
    views = [palm_view, back_view]
    go = np.stack([v.as_rotvec() for v in views for _ in POSES])
    hp = np.concatenate([poses] * len(views))
    with torch.no_grad():
        out = layer(torch.tensor(go, dtype=torch.float32), torch.tensor(hp, dtype=torch.float32))
        verts = out.vertices
        centre = (verts.amax(1, keepdim=True) + verts.amin(1, keepdim=True)) / 2
        verts = verts - centre + torch.tensor([0.0, 0.0, DEPTH])
        k = torch.tensor([[FOCAL, 0, IMAGE_SIZE / 2], [0, FOCAL, IMAGE_SIZE / 2], [0, 0, 1.0]])
        faces = layer.faces
        frags = rasterize(project(verts, k), faces, (IMAGE_SIZE, IMAGE_SIZE))
        uvs = torch.as_tensor(asset.uvs)[torch.as_tensor(asset.faces_uv, dtype=torch.long)][None]
        uv = interpolate(uvs, frags.face_id, frags.bary)
        tex = torch.as_tensor(checker_texture(asset)).permute(2, 0, 1)[None]
        colour = texture(tex, uv, frags.mask, background=1.0)
        normals = vertex_normals(verts, faces)
        n = torch.nn.functional.normalize(
            interpolate(normals, frags.face_id, frags.bary, faces), dim=-1
        )
        light = torch.nn.functional.normalize(torch.tensor([-0.4, -0.5, -1.0]), dim=0)
        shade = 0.3 + 0.7 * (n @ light).abs()  # both sides lit: inside faces show as such
        img = torch.where(frags.mask[..., None], colour * shade[..., None], colour)
    tiles = (img.clamp(0, 1).numpy() * 255).round().astype(np.uint8)
    rows = [
        np.concatenate(list(tiles[i * len(POSES) : (i + 1) * len(POSES)]), axis=1)
        for i in range(len(views))
    ]
    return np.concatenate(rows, axis=0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--asset", default=DEFAULT_ASSET, help="asset name or .npz path")
    parser.add_argument("--seed", type=int, default=0, help="seed of the 'random' pose")


def run(args: argparse.Namespace) -> None:
    from PIL import Image

    sheet = render_preview(load_asset(args.asset), args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(sheet).save(args.out)
    log.info(
        "wrote %s (%s: %s; top: palm view, bottom: back)", args.out, ", ".join(POSES), args.asset
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.render.preview",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    run(parser.parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
