"""Convert a user's `MANO_RIGHT.pkl` into a HandTex hand asset (`.npz`), chumpy-free.

MANO is license-gated, so nothing built here is committed: users run
`python -m handtex.assets build-mano --mano MANO_RIGHT.pkl --out mano_right.npz`
once and pass the `.npz` wherever an asset is taken. The pickle is opened with
the restricted unpickler (`safe_pickle`), so a tampered file cannot run code.

Conversion (MANO -> asset): joints = J_regressor @ v_template and
joint_shapedirs = J_regressor applied to shapedirs (first 10 betas); parents
from kintree_table must be `handtex.skeleton.MANO_PARENTS`; posedirs kept;
everything is translated so the rest wrist joint sits at the origin (the
offset is kept in provenance as `mano_wrist_offset`: MANO output = asset output
+ offset, for identical pose and betas with zero translation); faces are
made counter-clockwise from outside by a signed-volume test. MANO has no UVs:
they come from an OBJ, HTML's `uvs_right.pkl` or an xatlas unwrap
(`handtex.assets.uv_sources`).

Pose space: HandTex poses are 16 absolute joint rotations about MANO's flat
template, which is what HaMeR feeds `smplx.MANOLayer` (rotation matrices,
`pose2rot=False`; that forward adds neither the PCA basis nor `hands_mean`,
whatever `use_pca` / `flat_hand_mean` say). MANO's PCA pose space
(`hands_components`, `hands_mean`) is therefore not stored: parameters from a
pipeline that uses `flat_hand_mean=False` need `hands_mean` added to their 45
finger axis-angles first.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from handtex.assets.format import UV_MASK_SIZE, HandAsset, make_asset
from handtex.assets.safe_pickle import safe_load
from handtex.assets.uv_sources import load_uv_source
from handtex.files import file_sha256
from handtex.mesh import outward_winding
from handtex.skeleton import MANO_FINGERTIP_VERTEX_IDS, MANO_PARENTS, NUM_BETAS, NUM_JOINTS
from handtex.uv import uv_coverage_mask

__all__ = [
    "BUILDER_VERSION",
    "add_arguments",
    "build_mano_asset",
    "load_mano_arrays",
    "main",
    "parents_from_kintree",
    "run",
]

log = logging.getLogger(__name__)

BUILDER_VERSION = "1"
MANO_LICENSE_NOTE = (
    "MANO license (non-commercial research use only, https://mano.is.tue.mpg.de/license); "
    "this asset is derived from MANO: do not redistribute"
)
POSE_SPACE_NOTE = (
    "poses are 16 absolute joint rotations about MANO's flat template (as HaMeR feeds "
    "smplx.MANOLayer); MANO's PCA pose space (hands_components, hands_mean) is not stored: "
    "add hands_mean to parameters from flat_hand_mean=False pipelines"
)
REQUIRED_KEYS = ("v_template", "f", "weights", "J_regressor", "kintree_table", "shapedirs")


def load_mano_arrays(path: str | Path) -> dict[str, np.ndarray]:
    """Read a MANO pickle safely; returns its arrays (chumpy/sparse already densified).

    Raises ValueError listing missing keys, UnsafePickleError for a tampered file.
    """
    data = safe_load(path)
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ValueError(
            f"{path}: not a MANO model file, missing keys {missing} (found {sorted(data)})"
        )
    return data


def parents_from_kintree(kintree_table: np.ndarray) -> np.ndarray:
    """MANO's (2, J) kintree_table (row 0 parent, row 1 joint id) -> (J,) parents, -1 at root.

    The root's parent is stored as a huge unsigned value (uint32(-1)); any
    out-of-range parent becomes -1.
    """
    table = np.asarray(kintree_table).astype(np.int64)
    if table.ndim != 2 or table.shape[0] != 2:
        raise ValueError(f"kintree_table has shape {table.shape}, expected (2, J)")
    num = table.shape[1]
    parents = np.full(num, -2, dtype=np.int64)
    for parent, joint in table.T:
        if not 0 <= joint < num:
            raise ValueError(f"kintree_table names joint {joint}, outside [0, {num})")
        parents[joint] = parent if 0 <= parent < num else -1
    if (parents == -2).any():
        raise ValueError(f"kintree_table leaves joints {np.flatnonzero(parents == -2)} unset")
    return parents


def _check_shapes(d: dict[str, np.ndarray], path: Path) -> None:
    v = d["v_template"].shape[0]
    expected = {
        "v_template": (v, 3),
        "weights": (v, NUM_JOINTS),
        "J_regressor": (NUM_JOINTS, v),
        "kintree_table": (2, NUM_JOINTS),
    }
    for key, shape in expected.items():
        if d[key].shape != shape:
            raise ValueError(f"{path}: {key!r} has shape {d[key].shape}, expected {shape}")
    f = d["f"]
    if f.ndim != 2 or f.shape[1] != 3 or f.min() < 0 or f.max() >= v:
        raise ValueError(f"{path}: 'f' must be (F, 3) vertex ids in [0, {v}), got {f.shape}")
    sd = d["shapedirs"]
    if sd.ndim != 3 or sd.shape[:2] != (v, 3) or sd.shape[2] < NUM_BETAS:
        raise ValueError(f"{path}: 'shapedirs' has shape {sd.shape}, expected ({v}, 3, >=10)")
    if "posedirs" in d and d["posedirs"].shape[:2] != (v, 3):
        raise ValueError(
            f"{path}: 'posedirs' has shape {d['posedirs'].shape}, expected ({v}, 3, P)"
        )
    if v <= MANO_FINGERTIP_VERTEX_IDS.max():
        raise ValueError(
            f"{path}: {v} vertices, but MANO's fingertip vertices go up to "
            f"{MANO_FINGERTIP_VERTEX_IDS.max()}; is this MANO's 778-vertex topology?"
        )


def build_mano_asset(
    mano_pkl: str | Path,
    uv_source: str | Path | None = None,
    name: str = "mano_right",
    margin: float = 0.02,
) -> HandAsset:
    """Build a HandAsset from a MANO right-hand pickle.

    Args:
        mano_pkl: path to `MANO_RIGHT.pkl` (V=778 vertices, F=1538 faces, 16 joints).
        uv_source: an `.obj` with `vt`/`f v/vt`, HTML's `uvs_right.pkl`, or None / "auto"
            for an xatlas unwrap.
        name: the asset's name.
        margin: UV margin kept free on each side of [0,1]^2.
    Returns:
        The validated asset: vertices (V, 3) with the rest wrist joint at the origin,
        joints (16, 3), shapedirs (V, 3, 10), posedirs (V, 3, 135), per-corner UVs.
    """
    path = Path(mano_pkl)
    d = load_mano_arrays(path)
    _check_shapes(d, path)
    parents = parents_from_kintree(d["kintree_table"])
    if not np.array_equal(parents, MANO_PARENTS):
        raise ValueError(
            f"{path}: kinematic tree {parents.tolist()} is not MANO's right-hand tree "
            f"{MANO_PARENTS.tolist()}; is this a MANO hand model?"
        )
    v_template = np.asarray(d["v_template"], np.float64)
    faces_mano = np.asarray(d["f"], np.int64)
    j_regressor = np.asarray(d["J_regressor"], np.float64)
    shapedirs = np.asarray(d["shapedirs"], np.float64)[:, :, :NUM_BETAS]
    joints = j_regressor @ v_template
    joint_shapedirs = np.einsum("jv,vdk->jdk", j_regressor, shapedirs)
    if "J" in d and np.asarray(d["J"]).shape == joints.shape:
        gap = float(np.abs(np.asarray(d["J"]) - joints).max())
        if gap > 1e-4:
            log.warning("%s: stored 'J' differs from J_regressor @ v_template by %.2g m", path, gap)
    wrist_offset = joints[0].copy()

    faces, flipped = outward_winding(v_template, faces_mano)
    if flipped:
        log.info("%s: faces were clockwise from outside; flipped to CCW", path)
    if uv_source is None or str(uv_source) == "auto":
        # the unwrap's v-up choice is made against the final, outward faces
        layout = load_uv_source(None, v_template, faces, margin)
    else:
        layout = load_uv_source(uv_source, v_template, faces_mano, margin)
        if flipped:
            layout = layout.swap_corners()
    uvs, faces_uv = layout.uvs, layout.faces_uv

    provenance = {
        "source": "MANO",
        "source_file": path.name,
        "source_sha256": file_sha256(path),
        "license": MANO_LICENSE_NOTE,
        "builder": "handtex.assets.build_mano",
        "builder_version": BUILDER_VERSION,
        "uv_source": layout.provenance(),
        "mano_wrist_offset": [float(x) for x in wrist_offset],
        "mano_wrist_offset_note": "metres; MANO vertices/joints = asset ones + this offset",
        "faces_flipped": bool(flipped),
        "pose_space": POSE_SPACE_NOTE,
        "num_vertices": int(len(v_template)),
        "num_faces": int(len(faces)),
    }
    arrays = {
        "vertices": v_template - wrist_offset,
        "faces": faces,
        "uvs": uvs,
        "faces_uv": faces_uv,
        "lbs_weights": np.asarray(d["weights"], np.float64),
        "joints": joints - wrist_offset,
        "parents": parents,
        "shapedirs": shapedirs,
        "joint_shapedirs": joint_shapedirs,
        "tip_vertex_ids": MANO_FINGERTIP_VERTEX_IDS,
        "uv_mask": uv_coverage_mask(uvs, faces_uv, UV_MASK_SIZE),
        "posedirs": np.asarray(d["posedirs"], np.float64) if "posedirs" in d else None,
    }
    return make_asset(name, provenance, **arrays)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Register the build-mano options on `parser` (a subcommand parser or a fresh one)."""
    parser.add_argument(
        "--mano",
        required=True,
        type=Path,
        metavar="MANO_RIGHT.pkl",
        help="MANO right-hand model pickle from https://mano.is.tue.mpg.de (read without "
        "chumpy, with a restricted unpickler)",
    )
    parser.add_argument(
        "--uvs",
        default="auto",
        metavar="FILE.obj|uvs_right.pkl|auto",
        help="UV layout: an OBJ of the MANO mesh with vt and f v/vt lines, HTML's "
        "uvs_right.pkl, or 'auto' for an xatlas unwrap (default)",
    )
    parser.add_argument(
        "--out", required=True, type=Path, metavar="FILE.npz", help="asset file to write"
    )
    parser.add_argument("--name", default="mano_right", help="asset name (default mano_right)")
    parser.add_argument(
        "--margin", type=float, default=0.02, help="UV margin on each side of [0,1]^2"
    )
    return parser


def run(args: argparse.Namespace) -> Path:
    """Build and save the asset described by parsed `add_arguments` options; returns its path."""
    asset = build_mano_asset(args.mano, args.uvs, name=args.name, margin=args.margin)
    out = asset.save(args.out)
    print(
        f"wrote {out}: {asset.num_vertices} vertices, {asset.num_faces} faces, "
        f"{len(asset.uvs)} UV points ({asset.provenance['uv_source']['kind']}), "
        f"sha256 {asset.sha256[:12]}. Derived from MANO: do not redistribute."
    )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry: `python -m handtex.assets.build_mano --mano ... --out ...`."""
    parser = argparse.ArgumentParser(
        prog="build-mano",
        description="Convert MANO_RIGHT.pkl (+ optional UV layout) into a HandTex hand asset "
        ".npz. The result is MANO-licensed: keep it local, never commit it.",
    )
    add_arguments(parser)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    run(parser.parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
