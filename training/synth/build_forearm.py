"""Build the render-only forearm (`handtex/assets/anny_forearm.npz`) from Anny's full body.

The hand asset (`anny_right.npz`) is Anny's `hand.R` topology, cut at the wrist, so a render
of it shows a hand ending in an open ring, which no photo does. Anny's full body has the arm:
this takes its right lower arm (every body vertex whose strongest bone is `lowerarm01.R`,
`lowerarm02.R` or `wrist.R`, and is not a hand vertex) and the body faces between it and the
hand's wrist ring, and moves it into the hand asset's frame by the similarity that takes the
`hand.R` rest mesh onto the asset's template (same vertex order). The hand asset is not
changed: the forearm is a separate mesh whose faces index the hand's vertices at the seam
(ids < the hand's vertex count) and its own vertices after them, so at render time it is
glued to the posed hand exactly (`training.synth.forearm`).

Stored: `vertices` (Va, 3) own vertices in the asset frame (metres, wrist at the origin,
fingers +x), `faces` (Fa, 3) into [hand vertices | own vertices], wound outwards from the
arm's axis, `axial` (Va,) distance from the wrist along the arm (m), `around` (Va,) angle
about the arm's axis measured from the palm side (radians), `num_hand_vertices`, and a JSON
`provenance`. Needs the `assets` extra (anny) and a few minutes the first time (Anny's
cache): `python -m training.synth.build_forearm`.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from importlib import metadata
from pathlib import Path

import numpy as np

from handtex.assets import load_asset
from handtex.assets.format import ASSET_DIR

log = logging.getLogger("training.synth.build_forearm")
FOREARM_FILE = ASSET_DIR / "anny_forearm.npz"
ARM_BONES = ("lowerarm01.R", "lowerarm02.R", "wrist.R")
MATCH_TOLERANCE = 1e-5  # metres: a body vertex at a hand vertex's rest position is that vertex


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Scale s, rotation R (3, 3), translation t with dst ~ s R src + t, least squares
    (Umeyama), for corresponding (N, 3) point sets."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, sv, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag([1.0, 1.0, d]) @ vt
    scale = float((sv * [1.0, 1.0, d]).sum() / (a**2).sum())
    return scale, rot, md - scale * rot @ ms


def forearm_from_body(
    body_verts: np.ndarray,
    body_faces: np.ndarray,
    body_strongest_bone: np.ndarray,
    arm_bone_ids: list[int],
    hand_rest: np.ndarray,
    asset_vertices: np.ndarray,
) -> dict[str, np.ndarray]:
    """The forearm mesh in the asset frame (see the module docstring for the fields).

    Args:
        body_verts: (Vb, 3) Anny body rest vertices; body_faces: (Fb, 3) triangles.
        body_strongest_bone: (Vb,) each body vertex's largest-weight bone id.
        arm_bone_ids: bone ids whose vertices make the forearm.
        hand_rest: (Vh, 3) the `hand.R` rest vertices at the same phenotype as the body.
        asset_vertices: (Vh, 3) the hand asset's template (same order as `hand_rest`).
    """
    from scipy.spatial import cKDTree

    dist, body_of_hand = cKDTree(body_verts).query(hand_rest)
    if dist.max() > MATCH_TOLERANCE:
        raise ValueError(f"hand.R vertices not on the body mesh (max {dist.max():.2e} m)")
    n_hand = len(hand_rest)
    combined = np.full(len(body_verts), -1)
    combined[body_of_hand] = np.arange(n_hand)
    own = np.flatnonzero(np.isin(body_strongest_bone, arm_bone_ids) & (combined < 0))
    combined[own] = n_hand + np.arange(len(own))
    faces = combined[body_faces]
    keep = (faces >= 0).all(1) & (faces >= n_hand).any(1)
    faces = faces[keep]

    scale, rot, shift = similarity(hand_rest, asset_vertices)
    verts = (scale * body_verts[own] @ rot.T + shift).astype(np.float32)
    # The arm's axis: from the wrist (origin) to the far end's centre, about -x.
    axis = verts[verts @ [-1.0, 0.0, 0.0] > np.quantile(-verts[:, 0], 0.95)].mean(0)
    axis /= np.linalg.norm(axis)
    axial = verts @ axis
    radial = verts - axial[:, None] * axis
    palm = np.array([0.0, 1.0, 0.0]) - axis * axis[1]  # the palm normal, across the arm
    palm /= np.linalg.norm(palm)
    around = np.arctan2(radial @ np.cross(axis, palm), radial @ palm)

    # Outward winding: each face's normal points away from the axis.
    allv = np.concatenate([asset_vertices, verts])
    tri = allv[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre = tri.mean(1)
    out = centre - (centre @ axis)[:, None] * axis
    flip = (normal * out).sum(1) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return {
        "vertices": verts,
        "faces": faces.astype(np.int32),
        "axial": axial.astype(np.float32),
        "around": around.astype(np.float32),
        "axis": axis.astype(np.float32),
        "num_hand_vertices": np.int32(n_hand),
        "alignment_scale": np.float32(scale),
    }


def build(asset_name: str = "anny_right") -> dict[str, np.ndarray]:
    """Load Anny's body and hand at the default phenotype and cut out the forearm."""
    import anny
    import torch

    body = anny.Anny()
    hand = anny.Anny(rig="anny-hand.R", topology="hand.R")
    with torch.no_grad():
        body_rest = body.get_rest_vertices(body.get_phenotype_blendshape_coefficients())
        hand_rest = hand.get_rest_vertices(hand.get_phenotype_blendshape_coefficients())
    idx = body.vertex_bone_indices.numpy()
    w = body.vertex_bone_weights.numpy()
    strongest = idx[np.arange(len(idx)), w.argmax(1)]
    labels = list(body.bone_labels)
    asset = load_asset(asset_name)
    data = forearm_from_body(
        body_rest.reshape(-1, 3).numpy().astype(np.float64),
        body.faces.numpy(),
        strongest,
        [labels.index(b) for b in ARM_BONES],
        hand_rest.reshape(-1, 3).numpy().astype(np.float64),
        asset.vertices.astype(np.float64),
    )
    data["provenance"] = np.array(
        json.dumps(
            {
                "source": "anny",
                "anny_version": metadata.version("anny"),
                "anny_call": (
                    "anny.Anny() (body) and anny.Anny(rig='anny-hand.R', topology='hand.R')"
                ),
                "phenotype": "anny's default",
                "bones": list(ARM_BONES),
                "hand_asset": asset_name,
                "hand_asset_sha256": asset.sha256,
                "licenses": {
                    "code": "Apache-2.0 (Anny, NAVER Corp.)",
                    "data": "CC0-1.0 (MakeHuman / MPFB2 assets)",
                },
                "builder": "python -m training.synth.build_forearm",
            }
        )
    )
    return data


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.synth.build_forearm",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=FOREARM_FILE, help="npz to write")
    parser.add_argument("--asset", default="anny_right", help="the hand asset it attaches to")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    os.environ.setdefault("ANNY_CACHE_DIR", str(Path.home() / ".cache" / "anny"))
    data = build(args.asset)
    np.savez_compressed(args.out, **data)
    log.info(
        "wrote %s: %d vertices, %d faces, %.3f m of arm",
        args.out,
        len(data["vertices"]),
        len(data["faces"]),
        float(data["axial"].max()),
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
