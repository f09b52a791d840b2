"""Per-corner UV layouts for a mesh that ships without them (MANO): OBJ, HTML pickle, xatlas.

Every source returns a `UVLayout` aligned with the faces it was given:
`uvs[faces_uv[f, k]]` is the UV of corner k of face f (the OBJ convention; seams
split a vertex into several UV points). UVs are u right, v up (OBJ / PyTorch3D),
rescaled by `fit_uvs_to_unit_square` to fill [0,1]^2 with a small margin, aspect
kept; the affine map from the file's UVs is kept in `transform` so textures
authored for the original layout (HTML's) can be resampled.

The v-up check: with faces counter-clockwise seen from outside and a v-up
layout, UV triangles are counter-clockwise too (positive signed area), so
`positive_fraction` is near 1. A v-down or mirrored layout gives near 0. The
xatlas unwrap has no inherent up, so it is flipped to make most charts positive;
for file sources a low fraction is only logged, because a file cannot tell a
v-down layout from a deliberately mirrored one.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handtex.assets.safe_pickle import safe_load
from handtex.files import file_sha256

__all__ = [
    "UVLayout",
    "fit_uvs_to_unit_square",
    "flip_v",
    "load_uv_source",
    "read_obj",
    "unit_square_transform",
    "uv_positive_fraction",
    "uvs_from_html_pickle",
    "uvs_from_obj",
    "uvs_from_xatlas",
]

log = logging.getLogger(__name__)

HTML_UV_KEYS = (("verts_uvs", "faces_uvs"), ("vt", "ft"))


@dataclass(frozen=True)
class UVLayout:
    """A per-corner UV layout for F faces.

    Attributes:
        uvs: (Vt, 2) float64 UV points in [0, 1]^2, u right, v up.
        faces_uv: (F, 3) int64 ids into `uvs` per face corner.
        source: JSON-able description (kind, file name and sha256, ...).
        transform: JSON-able affine from the source UVs: uv = src * scale + offset
            (after an optional v flip, `flipped_v`).
    """

    uvs: np.ndarray
    faces_uv: np.ndarray
    source: dict
    transform: dict = field(default_factory=dict)

    @property
    def positive_fraction(self) -> float:
        return uv_positive_fraction(self.uvs, self.faces_uv)

    def swap_corners(self) -> UVLayout:
        """The layout for faces whose corners 1 and 2 were swapped (winding flip)."""
        return UVLayout(self.uvs, self.faces_uv[:, [0, 2, 1]], self.source, self.transform)

    def provenance(self) -> dict:
        """JSON-small summary for an asset's provenance."""
        return {
            **self.source,
            "transform": self.transform,
            "num_uv_points": int(len(self.uvs)),
            "positive_fraction": round(self.positive_fraction, 4),
        }


def unit_square_transform(uvs: np.ndarray, margin: float = 0.02) -> tuple[float, np.ndarray]:
    """Uniform scale and (2,) offset mapping `uvs` (N, 2) into [margin, 1 - margin]^2, centred."""
    uvs = np.asarray(uvs, dtype=np.float64)
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"margin must be in [0, 0.5), got {margin}")
    if uvs.ndim != 2 or uvs.shape[1] != 2 or len(uvs) == 0 or not np.isfinite(uvs).all():
        raise ValueError(f"uvs must be a finite (N, 2) array, got shape {uvs.shape}")
    lo, hi = uvs.min(0), uvs.max(0)
    extent = hi - lo
    if extent.max() <= 0:
        raise ValueError("uvs are all the same point; cannot fit them to the unit square")
    side = 1.0 - 2.0 * margin
    scale = side / extent.max()
    offset = margin + (side - extent * scale) / 2.0 - lo * scale
    return float(scale), offset


def fit_uvs_to_unit_square(uvs: np.ndarray, margin: float = 0.02) -> np.ndarray:
    """Rescale UVs (N, 2) to fill [0,1]^2 less `margin` on each side, aspect ratio kept.

    The longer UV extent spans [margin, 1 - margin]; the shorter one is centred.
    Returns (N, 2) float64, clipped to [0, 1] against rounding.
    """
    scale, offset = unit_square_transform(uvs, margin)
    return np.clip(np.asarray(uvs, np.float64) * scale + offset, 0.0, 1.0)


def uv_positive_fraction(uvs: np.ndarray, faces_uv: np.ndarray) -> float:
    """Fraction of non-degenerate UV triangles (F, 3) that are counter-clockwise in (u, v)."""
    tri = np.asarray(uvs, np.float64)[np.asarray(faces_uv)]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    nonzero = np.abs(area) > 1e-14
    return float((area[nonzero] > 0).mean()) if nonzero.any() else 0.0


def flip_v(uvs: np.ndarray) -> np.ndarray:
    """v -> 1 - v (between v-down and v-up conventions); (N, 2) -> (N, 2)."""
    out = np.array(uvs, dtype=np.float64)
    out[:, 1] = 1.0 - out[:, 1]
    return out


def _file_source(kind: str, path: Path) -> dict:
    return {
        "kind": kind,
        "file": path.name,
        "sha256": file_sha256(path),
    }


def _finish(
    raw_uvs: np.ndarray, faces_uv: np.ndarray, source: dict, margin: float, *, may_flip: bool
) -> UVLayout:
    """Fit to the unit square and apply / report the v-up check."""
    raw = np.asarray(raw_uvs, np.float64)
    faces_uv = np.asarray(faces_uv, np.int64)
    flipped = False
    if uv_positive_fraction(raw, faces_uv) < 0.5:
        if may_flip:
            raw, flipped = flip_v(raw), True
        else:
            log.warning(
                "%s: most UV triangles are clockwise for counter-clockwise faces: the layout "
                "looks v-down or mirrored (HandTex expects v up, as OBJ)",
                source.get("file", source["kind"]),
            )
    scale, offset = unit_square_transform(raw, margin)
    uvs = np.clip(raw * scale + offset, 0.0, 1.0)
    transform = {"flipped_v": flipped, "scale": scale, "offset": [float(o) for o in offset]}
    return UVLayout(uvs, faces_uv, source, transform)


def _check_faces_uv(faces_uv: np.ndarray, num_uvs: int, num_faces: int, where: str) -> None:
    if faces_uv.shape != (num_faces, 3):
        raise ValueError(
            f"{where}: UV faces have shape {faces_uv.shape}, the mesh has ({num_faces}, 3)"
        )
    if faces_uv.min() < 0 or faces_uv.max() >= num_uvs:
        raise ValueError(f"{where}: UV face ids outside [0, {num_uvs})")


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Parse `v`, `vt` and `f v/vt[/vn]` lines of an OBJ (polygons fan-triangulated).

    Returns:
        vertices (V, 3) float64, faces (F, 3) int64, uvs (Vt, 2) float64,
        faces_uv (F, 3) int64 (0-based; negative OBJ indices resolved).
    Raises ValueError if a face corner has no `vt` index.
    """
    path = Path(path)
    verts: list[list[float]] = []
    uvs: list[list[float]] = []
    faces: list[tuple[int, int, int]] = []
    faces_uv: list[tuple[int, int, int]] = []
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "vt":
            uvs.append([float(x) for x in parts[1:3]])
        elif parts[0] == "f":
            vids, tids = [], []
            for corner in parts[1:]:
                fields = corner.split("/")
                if len(fields) < 2 or not fields[1]:
                    raise ValueError(f"{path}:{lineno}: face corner {corner!r} has no vt index")
                v, t = int(fields[0]), int(fields[1])
                vids.append(v - 1 if v > 0 else len(verts) + v)
                tids.append(t - 1 if t > 0 else len(uvs) + t)
            for k in range(1, len(vids) - 1):
                faces.append((vids[0], vids[k], vids[k + 1]))
                faces_uv.append((tids[0], tids[k], tids[k + 1]))
    if not faces or not uvs:
        raise ValueError(f"{path}: no textured faces (`vt` lines and `f v/vt` faces) found")
    return (
        np.asarray(verts, np.float64).reshape(-1, 3),
        np.asarray(faces, np.int64),
        np.asarray(uvs, np.float64),
        np.asarray(faces_uv, np.int64),
    )


def _match_faces(
    faces: np.ndarray, obj_faces: np.ndarray, obj_faces_uv: np.ndarray, where: str
) -> np.ndarray:
    """faces_uv (F, 3) for `faces` from an OBJ whose faces have another order / corner rotation.

    Faces are matched by their sorted vertex triplet; corner k of a mesh face takes the
    UV of the OBJ corner holding the same vertex, so rotated or reversed OBJ faces map too.
    """
    lookup: dict[tuple[int, ...], list[int]] = {}
    for i, tri in enumerate(obj_faces):
        lookup.setdefault(tuple(sorted(tri.tolist())), []).append(i)
    faces_uv = np.empty_like(faces)
    missing = 0
    for f, tri in enumerate(faces):
        hits = lookup.get(tuple(sorted(tri.tolist())))
        if not hits:
            missing += 1
            continue
        j = hits.pop(0) if len(hits) > 1 else hits[0]  # duplicated faces: take them in turn
        corner = {int(v): int(t) for v, t in zip(obj_faces[j], obj_faces_uv[j], strict=True)}
        faces_uv[f] = [corner[int(v)] for v in tri]
    if missing:
        raise ValueError(
            f"{where}: {missing} of {len(faces)} mesh faces have no OBJ face with the same "
            "vertices; the OBJ is not in this mesh's vertex order (export it from the MANO "
            "template without reordering vertices)"
        )
    return faces_uv


def uvs_from_obj(
    path: str | Path, num_vertices: int, faces: np.ndarray, margin: float = 0.02
) -> UVLayout:
    """UVs from an OBJ of the same topology (vertex count and vertex order as `faces` (F, 3)).

    The OBJ's faces may come in any order and with rotated/reversed corners.
    Raises ValueError naming the mismatch if the vertex or face counts differ.
    """
    path = Path(path)
    faces = np.asarray(faces, np.int64)
    obj_verts, obj_faces, obj_uvs, obj_faces_uv = read_obj(path)
    if len(obj_verts) != num_vertices or len(obj_faces) != len(faces):
        raise ValueError(
            f"{path}: OBJ has {len(obj_verts)} vertices and {len(obj_faces)} triangles, the "
            f"mesh has {num_vertices} and {len(faces)}; the UV OBJ must share the mesh topology"
        )
    _check_faces_uv(obj_faces_uv, len(obj_uvs), len(faces), str(path))
    if np.array_equal(obj_faces, faces):
        faces_uv = obj_faces_uv
    else:
        faces_uv = _match_faces(faces, obj_faces, obj_faces_uv, str(path))
    return _finish(obj_uvs, faces_uv, _file_source("obj", path), margin, may_flip=False)


def uvs_from_html_pickle(path: str | Path, faces: np.ndarray, margin: float = 0.02) -> UVLayout:
    """UVs from HTML's `uvs_right.pkl` ({'verts_uvs': (Vt, 2), 'faces_uvs': (F, 3)}, or
    'vt' / 'ft'), whose face order is MANO's; read with the restricted unpickler."""
    path = Path(path)
    data = safe_load(path)
    for uv_key, face_key in HTML_UV_KEYS:
        if uv_key in data and face_key in data:
            break
    else:
        raise ValueError(
            f"{path}: expected keys 'verts_uvs' and 'faces_uvs' (or 'vt' and 'ft'), "
            f"found {sorted(map(str, data))}"
        )
    uvs = np.asarray(data[uv_key], np.float64)
    faces_uv = np.asarray(data[face_key], np.int64)
    if uvs.ndim != 2 or uvs.shape[1] != 2:
        raise ValueError(f"{path}: {uv_key!r} has shape {uvs.shape}, expected (Vt, 2)")
    _check_faces_uv(faces_uv, len(uvs), len(faces), str(path))
    return _finish(uvs, faces_uv, _file_source("html_pickle", path), margin, may_flip=False)


def uvs_from_xatlas(vertices: np.ndarray, faces: np.ndarray, margin: float = 0.02) -> UVLayout:
    """Automatic unwrap of (V, 3) / (F, 3) with xatlas; faces_uv keeps the input face order."""
    try:
        import xatlas
    except ImportError as err:  # optional `assets` extra
        raise ImportError(
            "automatic UV unwrapping needs xatlas: pip install 'handtex[assets]'"
        ) from err
    vertices = np.ascontiguousarray(vertices, np.float32)
    faces = np.ascontiguousarray(faces, np.uint32)
    _, indices, uvs = xatlas.parametrize(vertices, faces)
    _check_faces_uv(np.asarray(indices, np.int64), len(uvs), len(faces), "xatlas")
    source = {"kind": "xatlas", "xatlas_version": _xatlas_version()}
    return _finish(uvs, indices, source, margin, may_flip=True)


def _xatlas_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("xatlas")
    except PackageNotFoundError:
        return "unknown"


def load_uv_source(
    source: str | Path | None, vertices: np.ndarray, faces: np.ndarray, margin: float = 0.02
) -> UVLayout:
    """Dispatch on `source`: None or "auto" -> xatlas, `*.obj` -> OBJ, `*.pkl` -> HTML pickle.

    Args:
        source: path, "auto" or None.
        vertices: (V, 3) mesh vertices (only the count matters for file sources).
        faces: (F, 3) faces the layout must be aligned with.
    """
    if source is None or str(source) == "auto":
        return uvs_from_xatlas(vertices, faces, margin)
    path = Path(source)
    if not path.exists():
        raise FileNotFoundError(f"UV source not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".obj":
        return uvs_from_obj(path, len(vertices), faces, margin)
    if suffix in (".pkl", ".pickle"):
        return uvs_from_html_pickle(path, faces, margin)
    raise ValueError(
        f"UV source {path}: unknown kind {suffix!r}; pass an .obj with vt/f v/vt lines, "
        "HTML's uvs_right.pkl, or 'auto' for an xatlas unwrap"
    )
