"""The hand asset: one documented `.npz` that every part of HandTex takes instead of MANO.

Conventions (owned here):
- Metres. Canonical frame of the rest pose (a right hand): wrist joint at the
  origin, fingers pointing along +x (wrist -> middle MCP), thumb on the +z side
  (pinky MCP -> index MCP), hence, for a right hand, the palm faces +y.
  Builders rotate their source into this frame; MANO files keep their own.
- Faces are counter-clockwise seen from outside (normals point out of the hand).
- UVs: u right, v up, in [0,1]^2; texture row = (1 - v) * H. UVs are per corner:
  `faces_uv[f, k]` indexes `uvs` for corner k of face f (as in OBJ), so seams
  can split a vertex into several UV points.
- Joints and LBS weights are in MANO's 16-joint order (`handtex.skeleton`).
- Shape space: `vertices + shapedirs @ betas`, `joints + joint_shapedirs @ betas`
  with 10 betas, unit variance for the asset's shape distribution.
- Optional `posedirs` (V, 3, 135): MANO's pose correctives; absent for Anny.
- Optional `nail_mask` (224, 224) bool: fingernail texels (Anny's CC0 nail map).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from handtex.skeleton import MANO_PARENTS, NUM_BETAS, NUM_JOINTS

UV_MASK_SIZE = 224
FORMAT_VERSION = 1
ASSET_DIR = Path(__file__).resolve().parent
DEFAULT_ASSET = "anny_right"


@dataclass(frozen=True, eq=False)
class HandAsset:
    """A rigged, textured right hand. Shapes use V vertices, F faces, Vt UV points.

    Attributes:
        name: short identifier (file stem for committed assets).
        vertices: (V, 3) float32 rest template.
        faces: (F, 3) int32 vertex ids, CCW from outside.
        uvs: (Vt, 2) float32 UV points in [0, 1]^2.
        faces_uv: (F, 3) int32 ids into `uvs`, per face corner.
        lbs_weights: (V, 16) float32, rows sum to 1.
        joints: (16, 3) float32 rest joint positions (MANO order).
        parents: (16,) int64 parent of each joint, -1 for the wrist.
        shapedirs: (V, 3, 10) float32 vertex shape directions.
        joint_shapedirs: (16, 3, 10) float32 joint shape directions.
        tip_vertex_ids: (5,) int64 fingertip vertices (thumb, index, middle, ring, pinky).
        uv_mask: (224, 224) bool texels covered by a UV triangle (row 0 = v near 1).
        posedirs: optional (V, 3, 135) float32 pose-corrective offsets.
        nail_mask: optional (224, 224) bool fingernail texels, same layout as `uv_mask`.
        provenance: JSON-able dict (source, version, licenses, builder command).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    faces_uv: np.ndarray
    lbs_weights: np.ndarray
    joints: np.ndarray
    parents: np.ndarray
    shapedirs: np.ndarray
    joint_shapedirs: np.ndarray
    tip_vertex_ids: np.ndarray
    uv_mask: np.ndarray
    posedirs: np.ndarray | None = None
    nail_mask: np.ndarray | None = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])

    def validate(self) -> None:
        """Raise ValueError naming the first field that breaks the format."""
        v = self.vertices.shape[0]
        checks = [
            ("vertices", self.vertices.shape == (v, 3)),
            ("faces", self.faces.ndim == 2 and self.faces.shape[1] == 3),
            ("faces", self.faces.size and 0 <= self.faces.min() and self.faces.max() < v),
            ("uvs", self.uvs.ndim == 2 and self.uvs.shape[1] == 2),
            ("uvs", self.uvs.min() >= 0.0 and self.uvs.max() <= 1.0),
            ("faces_uv", self.faces_uv.shape == self.faces.shape),
            ("faces_uv", 0 <= self.faces_uv.min() and self.faces_uv.max() < len(self.uvs)),
            ("lbs_weights", self.lbs_weights.shape == (v, NUM_JOINTS)),
            ("lbs_weights", np.allclose(self.lbs_weights.sum(1), 1.0, atol=1e-4)),
            ("joints", self.joints.shape == (NUM_JOINTS, 3)),
            ("parents", np.array_equal(self.parents, MANO_PARENTS)),
            ("shapedirs", self.shapedirs.shape == (v, 3, NUM_BETAS)),
            ("joint_shapedirs", self.joint_shapedirs.shape == (NUM_JOINTS, 3, NUM_BETAS)),
            ("tip_vertex_ids", self.tip_vertex_ids.shape == (5,)),
            (
                "tip_vertex_ids",
                (0 <= self.tip_vertex_ids).all() and (self.tip_vertex_ids < v).all(),
            ),
            ("uv_mask", self.uv_mask.shape == (UV_MASK_SIZE, UV_MASK_SIZE)),
            ("uv_mask", self.uv_mask.dtype == np.bool_),
            ("posedirs", self.posedirs is None or self.posedirs.shape[:2] == (v, 3)),
            ("nail_mask", self.nail_mask is None or self.nail_mask.shape == self.uv_mask.shape),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"hand asset {self.name!r}: field {name!r} is malformed")

    @property
    def sha256(self) -> str:
        """Content hash of the arrays (stable across re-saves); the ONNX metadata carries it."""
        h = hashlib.sha256()
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                h.update(f.name.encode())
                h.update(str(value.dtype).encode() + str(value.shape).encode())
                h.update(np.ascontiguousarray(value).tobytes())
        return h.hexdigest()

    def save(self, path: str | Path) -> Path:
        """Write the asset as a compressed `.npz`; returns the path."""
        path = Path(path)
        arrays = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        }
        meta = {"name": self.name, "format_version": FORMAT_VERSION, "provenance": self.provenance}
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)
        return path


_DTYPES = {
    "vertices": np.float32,
    "faces": np.int32,
    "uvs": np.float32,
    "faces_uv": np.int32,
    "lbs_weights": np.float32,
    "joints": np.float32,
    "parents": np.int64,
    "shapedirs": np.float32,
    "joint_shapedirs": np.float32,
    "tip_vertex_ids": np.int64,
    "uv_mask": np.bool_,
    "posedirs": np.float32,
    "nail_mask": np.bool_,
}


def make_asset(name: str, provenance: dict | None = None, **arrays: np.ndarray) -> HandAsset:
    """Build a HandAsset, casting every array to the format's dtype."""
    cast = {k: (None if a is None else np.asarray(a, dtype=_DTYPES[k])) for k, a in arrays.items()}
    return HandAsset(name=name, provenance=provenance or {}, **cast)


def load_asset(name_or_path: str | Path = DEFAULT_ASSET) -> HandAsset:
    """Load a committed asset by name (e.g. "anny_right") or any asset `.npz` by path."""
    path = Path(name_or_path)
    if path.suffix != ".npz":
        candidate = ASSET_DIR / f"{name_or_path}.npz"
        if not candidate.exists():
            known = sorted(p.stem for p in ASSET_DIR.glob("*.npz"))
            raise FileNotFoundError(
                f"no hand asset named {name_or_path!r}; committed assets: {known}, "
                "or pass the path of an asset .npz"
            )
        path = candidate
    if not path.exists():
        raise FileNotFoundError(f"hand asset file not found: {path}")
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"{path}: asset format version {meta.get('format_version')}, "
                f"this HandTex reads {FORMAT_VERSION}; rebuild it with `python -m handtex.assets`"
            )
        arrays = {k: data[k] for k in data.files if k != "meta"}
    return make_asset(meta["name"], meta.get("provenance"), **arrays)
