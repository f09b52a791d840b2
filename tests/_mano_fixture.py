"""Test fixtures in MANO's layout, made of random arrays (no MANO data is ever committed).

`write_py2_pickle` writes a pickle the way Python 2 did for MANO: protocol 2,
byte strings as py2 `str` opcodes, py2-era module paths (`numpy.core.multiarray`,
`scipy.sparse.csc`, `__builtin__`), and chumpy objects as `chumpy.ch.Ch` with a
`__dict__` state holding the value under 'x'. `FakeCh` only exists here; the
loader under test never imports chumpy.

`tube_hand_mesh` is a closed-but-for-the-wrist surface with MANO's exact counts
(778 vertices, 1538 faces, a 16-edge wrist opening): 48 rings of 16 vertices
along +x, a 9-vertex ring and a fingertip apex; faces CCW seen from outside.
"""

from __future__ import annotations

import io
import pickle
import struct
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from handtex.skeleton import MANO_PARENTS

MANO_ROOT_PARENT = 4294967295  # MANO stores the root's parent as uint32(-1)
_PY2_MODULE_NAMES = {
    "numpy._core.multiarray": "numpy.core.multiarray",
    "numpy._core.numeric": "numpy.core.numeric",
    "scipy.sparse._csc": "scipy.sparse.csc",
    "scipy.sparse._csr": "scipy.sparse.csr",
    "builtins": "__builtin__",
    "copyreg": "copy_reg",
}


class FakeCh:
    """Pickles like `chumpy.ch.Ch`: default object protocol, `__dict__` state with 'x'."""

    def __init__(self, x: np.ndarray) -> None:
        self.x = np.asarray(x)
        self._dirty_vars = set()  # real Ch states carry bookkeeping next to 'x'


FakeCh.__module__ = "chumpy.ch"
FakeCh.__qualname__ = FakeCh.__name__ = "Ch"


class _Py2Pickler(pickle._Pickler):
    """Pure-Python pickler emitting py2 `str` opcodes for bytes and py2 module paths."""

    dispatch = dict(pickle._Pickler.dispatch)

    def _write_py2_str(self, data: bytes) -> None:
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)

    def save_py2_str(self, obj: bytes) -> None:
        self._write_py2_str(obj)
        self.memoize(obj)

    dispatch[bytes] = save_py2_str

    def save_py2_text(self, obj: str) -> None:
        self._write_py2_str(obj.encode("latin1"))  # py2 keys and strings were byte strings
        self.memoize(obj)

    dispatch[str] = save_py2_text

    def save_global(self, obj: object, name: str | None = None) -> None:
        module = getattr(obj, "__module__", None) or "builtins"
        name = name or obj.__qualname__
        module = _PY2_MODULE_NAMES.get(module, module)
        self.write(pickle.GLOBAL + module.encode() + b"\n" + name.encode() + b"\n")
        self.memoize(obj)

    dispatch[type] = save_global


def py2_pickle_bytes(obj: object) -> bytes:
    buf = io.BytesIO()
    _Py2Pickler(buf, protocol=2).dump(obj)
    return buf.getvalue()


def write_py2_pickle(obj: object, path: Path) -> Path:
    path.write_bytes(py2_pickle_bytes(obj))
    return path


def _ring_strip(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles joining ring `a` (nearer the wrist) to ring `b`, both CCW about +x."""
    ta, tb = np.arange(len(a)) / len(a), np.arange(len(b)) / len(b)
    i = j = 0
    tris = []
    while i < len(a) or j < len(b):
        next_a = ta[i + 1] if i + 1 < len(a) else 1.0
        next_b = tb[j + 1] if j + 1 < len(b) else 1.0
        if i < len(a) and (j >= len(b) or next_a <= next_b):
            tris.append((a[i % len(a)], a[(i + 1) % len(a)], b[j % len(b)]))
            i += 1
        else:
            tris.append((a[i % len(a)], b[(j + 1) % len(b)], b[j % len(b)]))
            j += 1
    return tris


def tube_hand_mesh() -> tuple[np.ndarray, np.ndarray]:
    """(778, 3) vertices in metres and (1538, 3) CCW-outward faces, open at the wrist (x=0)."""
    rings, verts = [], []
    xs = np.linspace(0.0, 0.17, 49)
    for x, n in zip(xs, [16] * 48 + [9], strict=True):
        theta = 2 * np.pi * np.arange(n) / n
        r = 0.035 * np.sqrt(max(1e-3, 1 - (x / 0.18) ** 4))
        ring = np.stack([np.full(n, x), r * np.cos(theta), 0.6 * r * np.sin(theta)], 1)
        rings.append(np.arange(len(verts), len(verts) + n))
        verts.extend(ring)
    apex = len(verts)
    verts.append([0.18, 0.0, 0.0])
    faces = []
    for a, b in zip(rings[:-1], rings[1:], strict=True):
        faces += _ring_strip(a, b)
    last = rings[-1]
    faces += [(last[i], last[(i + 1) % len(last)], apex) for i in range(len(last))]
    return np.asarray(verts, np.float64), np.asarray(faces, np.int64)


def cylindrical_uvs(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-corner UVs (3F, 2) / faces_uv (F, 3): u = angle about x, v = x; seams split per face."""
    corners = vertices[faces]  # (F, 3, 3)
    u = (np.arctan2(corners[..., 2], corners[..., 1]) / (2 * np.pi)) % 1.0
    wrap = (u.max(1, keepdims=True) - u) > 0.5
    u = u + wrap  # a face across the seam continues past u = 1
    v = corners[..., 0] / vertices[:, 0].max()
    uvs = np.stack([u, v], -1).reshape(-1, 2)
    return uvs, np.arange(len(uvs)).reshape(-1, 3)


def random_mano_dict(
    seed: int = 0,
    *,
    parents: np.ndarray | None = None,
    reverse_winding: bool = False,
    chumpy: bool = True,
) -> dict:
    """A dict with MANO_RIGHT.pkl's keys, shapes and types, filled with random values."""
    rng = np.random.default_rng(seed)
    vertices, faces = tube_hand_mesh()
    vertices = vertices + np.array([0.09, 0.005, 0.006])  # MANO's wrist is not at the origin
    if reverse_winding:
        faces = faces[:, ::-1]
    nv = len(vertices)
    rows, cols, vals = [], [], []
    for j in range(16):
        ids = rng.choice(nv, size=8, replace=False)
        w = rng.random(8) + 0.1
        rows += [j] * 8
        cols += list(ids)
        vals += list(w / w.sum())
    j_regressor = sp.csc_matrix((vals, (rows, cols)), shape=(16, nv))
    weights = rng.random((nv, 16)) ** 4
    weights /= weights.sum(1, keepdims=True)
    parents = MANO_PARENTS if parents is None else np.asarray(parents)
    kintree = np.stack([np.where(parents < 0, MANO_ROOT_PARENT, parents), np.arange(16)])
    shapedirs = rng.normal(scale=1e-3, size=(nv, 3, 10))
    posedirs = rng.normal(scale=1e-4, size=(nv, 3, 135))
    wrap = FakeCh if chumpy else np.asarray
    return {
        "v_template": vertices,
        "f": faces.astype(np.uint32),
        "weights": weights,
        "J_regressor": j_regressor,
        "kintree_table": kintree.astype(np.int64),
        "shapedirs": wrap(shapedirs),
        "posedirs": posedirs,
        "J": j_regressor @ vertices,
        "hands_components": rng.normal(size=(45, 45)),
        "hands_mean": rng.normal(scale=0.1, size=45),
        "hands_coeffs": rng.normal(size=(100, 45)),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }


def write_mano_pickle(path: Path, seed: int = 0, **kwargs) -> tuple[Path, dict]:
    """Write a MANO-layout py2 pickle; returns the path and the dict it holds."""
    data = random_mano_dict(seed, **kwargs)
    return write_py2_pickle(data, path), data


def write_uv_obj(
    path: Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray,
    faces_uv: np.ndarray,
    rng: np.random.Generator | None = None,
) -> Path:
    """An OBJ with `v`, `vt` and `f v/vt` lines; with `rng`, faces are shuffled and their
    corners rotated (winding kept), as a re-exported mesh would have them."""
    faces, faces_uv = np.asarray(faces), np.asarray(faces_uv)
    if rng is not None:
        order = rng.permutation(len(faces))
        shift = rng.integers(0, 3, size=len(faces))
        roll = (np.arange(3)[None] + shift[:, None]) % 3
        faces = np.take_along_axis(faces[order], roll[order], 1)
        faces_uv = np.take_along_axis(faces_uv[order], roll[order], 1)
    lines = ["# HandTex test fixture"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
    lines += [
        "f " + " ".join(f"{a + 1}/{t + 1}" for a, t in zip(f, ft, strict=True))
        for f, ft in zip(faces, faces_uv, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_html_uvs(
    path: Path, uvs: np.ndarray, faces_uv: np.ndarray, keys=("verts_uvs", "faces_uvs")
):
    """HTML's `uvs_right.pkl` layout: {'verts_uvs': (Vt, 2), 'faces_uvs': (F, 3)}."""
    return write_py2_pickle(
        {keys[0]: np.asarray(uvs, np.float32), keys[1]: np.asarray(faces_uv)}, path
    )
