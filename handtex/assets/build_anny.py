"""Build the open default hand asset from the right hand of Anny (PyPI `anny`).

Anny (Apache-2.0 code, CC0 MakeHuman data) has a hand-only topology
(`topology='hand.R'`, 1609 vertices, 3196 triangles) rigged with 21 bones:
`root` and `wrist.R` (same head), the thumb `finger1-1..3.R`, then for index to
pinky a `metacarpal{1..4}.R` followed by `finger{2..5}-1..3.R`. We map it onto
MANO's 16 joints: a bone rotates about its head, so a finger bone's head is the
MANO joint that moves it; `root`, `wrist.R` and the metacarpals are folded into
the wrist (MANO has no metacarpal joints, its palm is rigid). The shape space is
a PCA of rest shapes over sampled adult phenotypes, scaled to unit variance.
The source sits where the hand is on the full body; we move the wrist to the
origin and rotate into the asset's canonical frame (`handtex.assets.format`).

Needs the `assets` extra; run once: `python -m handtex.assets build-anny`.
"""

from __future__ import annotations

import logging
import os
from importlib import metadata
from pathlib import Path

import numpy as np

from handtex.assets.format import ASSET_DIR, UV_MASK_SIZE, HandAsset, make_asset
from handtex.assets.uv_sources import unit_square_transform
from handtex.mesh import outward_winding
from handtex.skeleton import FINGERTIP_ORDER, MANO_JOINT_NAMES, NUM_BETAS
from handtex.uv import texel_centres_uv, uv_coverage_mask

log = logging.getLogger(__name__)

# Anny finger number -> MANO finger name (MakeHuman counts from the thumb).
ANNY_FINGERS = {1: "thumb", 2: "index", 3: "middle", 4: "ring", 5: "pinky"}
# Adults only: Anny's age axis runs newborn (0) -> old (1); 0.5 is a young adult.
PHENOTYPE_RANGES = {
    "gender": (0.0, 1.0),
    "age": (0.45, 1.0),
    "muscle": (0.0, 1.0),
    "weight": (0.0, 1.0),
    "height": (0.0, 1.0),
    "proportions": (0.0, 1.0),
}
NAIL_TEXTURE = "data/mpfb2/textures/mpfb_fingernails.jpg"


def anny_bone_to_mano_joint(bone_labels: list[str]) -> np.ndarray:
    """For each Anny bone label, the MANO joint (0..15) whose rotation moves it.

    Returns:
        (21,) int array.
    """
    out = []
    for label in bone_labels:
        name = label.removesuffix(".R")
        if name.startswith("finger"):
            finger, segment = name.removeprefix("finger").split("-")
            out.append(MANO_JOINT_NAMES.index(f"{ANNY_FINGERS[int(finger)]}{segment}"))
        elif name in ("root", "wrist") or name.startswith("metacarpal"):
            out.append(0)
        else:
            raise ValueError(f"unexpected Anny bone {label!r}")
    return np.asarray(out)


def canonical_rotation(joints: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) taking source coordinates into the canonical frame.

    Rows are the canonical axes in source coordinates: x = wrist -> middle MCP,
    z = pinky MCP -> index MCP made orthogonal to x, y = z cross x.
    """
    j = {n: joints[i] for i, n in enumerate(MANO_JOINT_NAMES)}
    x = j["middle1"] - j["wrist"]
    x /= np.linalg.norm(x)
    z = j["index1"] - j["pinky1"]
    z -= x * (z @ x)
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def fingertip_vertices(vertices: np.ndarray, joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The vertex at the end of each distal segment: (5,) ids in FINGERTIP_ORDER.

    Among vertices skinned mostly to a finger's last joint, the one farthest
    along that segment's direction (previous joint -> last joint).
    """
    dominant = weights.argmax(1)
    tips = []
    for finger in FINGERTIP_ORDER:
        last = MANO_JOINT_NAMES.index(f"{finger}3")
        direction = joints[last] - joints[last - 1]
        ids = np.flatnonzero(dominant == last)
        tips.append(ids[np.argmax((vertices[ids] - joints[last]) @ direction)])
    return np.asarray(tips)


def nail_mask_in_hand_uv(
    nail_map: np.ndarray, scale: float, offset: np.ndarray, size: int
) -> np.ndarray:
    """Resample a body-atlas nail map into the hand's rescaled UV layout.

    Args:
        nail_map: (Ha, Wa) grey image in the body atlas (row 0 = v 1).
        scale, offset: the atlas -> hand UV map (`unit_square_transform`), inverted per texel.
    Returns:
        (size, size) bool.
    """
    atlas = (texel_centres_uv(size, size) - offset) / scale
    h, w = nail_map.shape
    cols = np.clip((atlas[..., 0] * w).astype(int), 0, w - 1)
    rows = np.clip(((1.0 - atlas[..., 1]) * h).astype(int), 0, h - 1)
    return nail_map[rows, cols] > 127


def sample_phenotypes(count: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.uniform(lo, hi, count) for k, (lo, hi) in PHENOTYPE_RANGES.items()}


def shape_space(
    vertices: np.ndarray, joints: np.ndarray, num_betas: int = NUM_BETAS
) -> tuple[np.ndarray, ...]:
    """PCA of sampled rest shapes, vertices and joints together.

    Args:
        vertices: (N, V, 3), joints: (N, 16, 3) canonical-frame rest shapes.
    Returns:
        mean vertices (V, 3), mean joints (16, 3), shapedirs (V, 3, B),
        joint_shapedirs (16, 3, B), explained variance ratio (B,).
    """
    n, v, _ = vertices.shape
    x = np.concatenate([vertices.reshape(n, -1), joints.reshape(n, -1)], axis=1)
    mean = x.mean(0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    std = s[:num_betas] / np.sqrt(n - 1)
    dirs = (vt[:num_betas] * std[:, None]).T  # unit-variance betas
    ratio = s[:num_betas] ** 2 / np.sum(s**2)
    sd = dirs[: v * 3].reshape(v, 3, num_betas)
    jd = dirs[v * 3 :].reshape(-1, 3, num_betas)
    return mean[: v * 3].reshape(v, 3), mean[v * 3 :].reshape(-1, 3), sd, jd, ratio


def build_anny_asset(num_shapes: int = 2000, seed: int = 0) -> HandAsset:
    """Convert Anny's right hand into a HandAsset (takes about a minute the first time)."""
    import anny
    import torch

    model = anny.Anny(rig="anny-hand.R", topology="hand.R")
    bone_to_joint = anny_bone_to_mano_joint(list(model.bone_labels))

    # Rest shapes of sampled phenotypes: linear blendshapes of vertices and bone heads.
    pheno = sample_phenotypes(num_shapes, seed)
    with torch.no_grad():
        coeffs = model.get_phenotype_blendshape_coefficients(
            **{k: torch.as_tensor(a, dtype=model.dtype) for k, a in pheno.items()}
        )
        verts = model.get_rest_vertices(coeffs).numpy()  # (N, V, 3)
        heads = (
            model.template_bone_heads[None]
            + torch.einsum("nc,cbk->nbk", coeffs, model.bone_heads_blendshapes)
        ).numpy()  # (N, 21, 3)
    first_bone = [list(bone_to_joint).index(j) if j else 1 for j in range(16)]
    joints = heads[:, first_bone]  # the head of the first bone mapped to each joint

    # Dense LBS weights over MANO joints (6 sparse influences per vertex in Anny).
    idx = model.vertex_bone_indices.numpy()
    w = model.vertex_bone_weights.numpy()
    weights = np.zeros((idx.shape[0], 16))
    np.add.at(weights, (np.arange(idx.shape[0])[:, None], bone_to_joint[idx]), w)
    weights /= weights.sum(1, keepdims=True)

    # Canonical frame from the average shape; every sample gets its own wrist origin.
    rot = canonical_rotation(joints.mean(0))
    wrist = joints[:, :1]
    verts = (verts - wrist) @ rot.T
    joints = (joints - wrist) @ rot.T
    v_mean, j_mean, shapedirs, joint_shapedirs, ratio = shape_space(verts, joints)
    # Joints are linear in the same coefficients, so the wrist stays at the origin exactly.
    j_mean[0] = 0.0
    joint_shapedirs[0] = 0.0

    faces = model.faces.numpy()
    faces_uv_atlas = model.face_texture_coordinate_indices.numpy()
    used, faces_uv = np.unique(faces_uv_atlas, return_inverse=True)
    faces_uv = faces_uv.reshape(faces.shape)
    atlas_uv = model.texture_coordinates.numpy()[used]
    scale, offset = unit_square_transform(atlas_uv)
    uvs = np.clip(atlas_uv * scale + offset, 0.0, 1.0)
    faces, flipped = outward_winding(v_mean, faces)
    if flipped:
        faces_uv = faces_uv[:, [0, 2, 1]]

    nail_path = Path(anny.__file__).parent / NAIL_TEXTURE
    from PIL import Image

    nail_map = np.asarray(Image.open(nail_path).convert("L"))
    nail_mask = nail_mask_in_hand_uv(nail_map, scale, offset, UV_MASK_SIZE)

    provenance = {
        "source": "anny",
        "anny_version": metadata.version("anny"),
        "anny_call": "anny.Anny(rig='anny-hand.R', topology='hand.R')",
        "licenses": {
            "code": "Apache-2.0 (Anny, NAVER Corp.)",
            "data": "CC0-1.0 (MakeHuman / MPFB2 assets)",
        },
        "builder": "python -m handtex.assets build-anny",
        "shape_space": {
            "num_samples": num_shapes,
            "seed": seed,
            "phenotype_ranges": PHENOTYPE_RANGES,
            "explained_variance_ratio": [round(float(r), 6) for r in ratio],
        },
        "joint_mapping": "finger bone head -> MANO joint; root, wrist, metacarpals -> wrist",
        "nail_mask": NAIL_TEXTURE,
    }
    return make_asset(
        "anny_right",
        provenance,
        vertices=v_mean,
        faces=faces,
        uvs=uvs,
        faces_uv=faces_uv,
        lbs_weights=weights,
        joints=j_mean,
        parents=np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]),
        shapedirs=shapedirs,
        joint_shapedirs=joint_shapedirs,
        tip_vertex_ids=fingertip_vertices(v_mean, j_mean, weights),
        uv_mask=uv_coverage_mask(uvs, faces_uv, UV_MASK_SIZE),
        nail_mask=nail_mask,
    )


def add_arguments(parser) -> None:
    parser.add_argument(
        "--out", type=Path, default=ASSET_DIR / "anny_right.npz", help="asset file to write"
    )
    parser.add_argument("--num-shapes", type=int, default=2000, help="phenotypes sampled for PCA")
    parser.add_argument("--seed", type=int, default=0, help="seed of the phenotype sampling")


def run(args) -> None:
    os.environ.setdefault("ANNY_CACHE_DIR", str(Path.home() / ".cache" / "anny"))
    asset = build_anny_asset(args.num_shapes, args.seed)
    asset.save(args.out)
    log.info(
        "wrote %s: %d vertices, %d faces, %d UV points, sha256 %s",
        args.out,
        asset.num_vertices,
        asset.num_faces,
        len(asset.uvs),
        asset.sha256[:12],
    )
