"""Mesh helpers: orientation of triangle meshes (asset builders), vertex normals (shading).

Numpy twin of `training.render.normals` for `vertex_normals`; a test holds them together.
"""

from __future__ import annotations

import numpy as np


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by (V, 3) / (F, 3), positive when faces are CCW from outside.

    Open meshes (MANO is open at the wrist) are treated as if every boundary loop were
    closed by a fan to one common point: using that point as the apex of the per-face
    tetrahedra, the fans add no volume, so the sum over the real faces is the capped
    volume, independent of where the mesh sits.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = len(v)
    codes = directed[:, 0] * n + directed[:, 1]
    reverse = directed[:, 1] * n + directed[:, 0]
    boundary = directed[~np.isin(reverse, codes)]
    apex = v[np.unique(boundary)].mean(0) if len(boundary) else v.mean(0)
    a, b, c = (v[f[:, k]] - apex for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def outward_winding(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, bool]:
    """Faces (F, 3) made CCW from outside (corners 1, 2 swapped if the volume is negative).

    Returns the faces and whether they were flipped.
    """
    volume = signed_volume(vertices, faces)
    if volume == 0.0:
        raise ValueError("mesh encloses no volume; cannot decide its outside")
    if volume < 0:
        return np.asarray(faces)[:, [0, 2, 1]], True
    return np.asarray(faces), False


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) of (V, 3) / (F, 3), outward for CCW faces.

    Same definition as the torch `training.render.normals.vertex_normals`; a vertex in no
    face gets a zero normal.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    # Edges as (3, F) coordinate rows (1-D gathers; `np.cross` on (F, 3) is 3x slower).
    vt = np.ascontiguousarray(v.T)
    p0 = vt[:, f[:, 0]]
    a, b = vt[:, f[:, 1]] - p0, vt[:, f[:, 2]] - p0
    # The cross product's length is twice the area: area weighting for free.
    face_normals = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    # Each face's normal added to its three corners, summed per vertex by `bincount` in the
    # order `np.add.at` would add them (corner 0 of every face, then 1, then 2), 4x faster.
    corner = f.T.reshape(-1)
    out = np.stack([np.bincount(corner, np.tile(n, 3), len(v)) for n in face_normals], axis=1)
    length = np.linalg.norm(out, axis=-1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)
