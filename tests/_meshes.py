"""Tiny test meshes shared by the rendering tests (numpy, float64, faces CCW from outside).

A plain module rather than a conftest so tests import exactly what they use.
"""

from __future__ import annotations

import numpy as np

_ICOSAHEDRON_FACES = np.array(
    [
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
        [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
        [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ]
)  # fmt: skip


def _icosahedron() -> np.ndarray:
    t = (1.0 + 5.0**0.5) / 2.0
    v = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        dtype=np.float64,
    )
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def weld(points: np.ndarray, faces: np.ndarray, decimals: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices so neighbouring triangles share them (needed for adjacency)."""
    _, first, inverse = np.unique(
        np.round(points, decimals), axis=0, return_index=True, return_inverse=True
    )
    return points[first], inverse.reshape(-1)[faces]


def icosphere(freq: int = 2, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Geodesic sphere: each icosahedron face split into freq^2 triangles (20 * freq^2 faces).

    Returns:
        vertices (V, 3) and faces (F, 3), CCW seen from outside.
    """
    base = _icosahedron()
    points, tris = [], []
    for a, b, c in base[_ICOSAHEDRON_FACES]:
        index = {}
        for i in range(freq + 1):
            for j in range(freq + 1 - i):
                index[i, j] = len(points)
                points.append(a + (b - a) * i / freq + (c - a) * j / freq)
        for i in range(freq):
            for j in range(freq - i):
                tris.append([index[i, j], index[i + 1, j], index[i, j + 1]])
                if i + j < freq - 1:
                    tris.append([index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]])
    pts = np.array(points)
    pts = radius * pts / np.linalg.norm(pts, axis=1, keepdims=True)
    return weld(pts, np.array(tris))


def box(
    size: tuple[float, float, float] = (1.0, 1.0, 1.0), n: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Axis-aligned box centred at the origin, each side an n x n grid of quads.

    UVs: the six sides tile a 3 x 2 atlas (one cell per side, small margin), per corner.
    Returns:
        vertices (V, 3), faces (F, 3) CCW from outside, uvs (Vt, 2), faces_uv (F, 3).
    """
    half = np.asarray(size, np.float64) / 2.0
    points, tris, uvs = [], [], []
    # (normal axis, sign): the side's two in-plane axes are chosen so (e1 x e2) = outward normal.
    sides = [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]
    for s, (axis, sign) in enumerate(sides):
        e1 = np.zeros(3)
        e2 = np.zeros(3)
        e1[(axis + 1) % 3] = 1.0
        e2[(axis + 2) % 3] = 1.0
        if sign < 0:
            e1, e2 = e2, e1
        normal = np.zeros(3)
        normal[axis] = sign
        cell = np.array([s % 3, s // 3], np.float64)
        base = len(points)
        for i in range(n + 1):
            for j in range(n + 1):
                a, b = i / n * 2 - 1, j / n * 2 - 1
                points.append((normal + a * e1 + b * e2) * half)
                uvs.append((cell + 0.05 + 0.9 * np.array([i / n, j / n])) / np.array([3.0, 2.0]))
        for i in range(n):
            for j in range(n):
                q = [base + i * (n + 1) + j, base + (i + 1) * (n + 1) + j]
                q += [base + (i + 1) * (n + 1) + j + 1, base + i * (n + 1) + j + 1]
                tris += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    faces_uv = np.array(tris)
    vertices, faces = weld(np.array(points), faces_uv)
    return vertices, faces, np.array(uvs), faces_uv


def random_triangles(
    rng: np.random.Generator, num_faces: int, height: int, width: int, depth=(1.0, 3.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Independent random screen-space triangles (x_pix, y_pix, z) overlapping the image.

    Returns:
        vertices (3 F, 3) and faces (F, 3).
    """
    centre = rng.uniform([0, 0], [width, height], size=(num_faces, 1, 2))
    scale = rng.uniform(1.0, 0.5 * max(height, width), size=(num_faces, 1, 1))
    xy = centre + scale * rng.uniform(-1, 1, size=(num_faces, 3, 2))
    z = rng.uniform(*depth, size=(num_faces, 3, 1))
    verts = np.concatenate([xy, z], axis=-1).reshape(-1, 3)
    return verts, np.arange(3 * num_faces).reshape(num_faces, 3)


def checker(size: int = 64, cells: int = 8) -> np.ndarray:
    """(size, size, 3) float checker texture with a colour gradient (so no two cells match)."""
    r, c = np.mgrid[0:size, 0:size] / size
    on = ((np.floor(r * cells) + np.floor(c * cells)) % 2).astype(np.float64)
    return np.stack([0.2 + 0.6 * on, 0.1 + 0.8 * c, 0.1 + 0.8 * r], axis=-1)


def look_at_camera(size: int, focal: float | None = None) -> np.ndarray:
    """(3, 3) pinhole intrinsics for a square image, principal point at the centre."""
    f = focal if focal is not None else 1.2 * size
    return np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
