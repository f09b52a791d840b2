"""Held objects: procedural 3D things in the hand (a cup or bottle, a phone or book, a ball, a
pen or handle) or between the camera and the hand, rendered together with the hand so the
z-buffer decides what is in front.

Meshes are numpy-built in their own frame: centred at the origin, the main axis along z,
closed, wound counter-clockwise seen from outside (cross(v1 - v0, v2 - v0) points out, as
the hand's faces do), with outward unit normals and UVs in [0, 1] per vertex. Vertices are
duplicated along creases and UV seams (flat box sides, sharp cylinder rims), so shading uses
the mesh's own normals and `welded` gives the faces over position-unique vertex ids, for the
adjacency that antialiasing's silhouette test needs.

Placement works on the hand's camera-frame keypoints (OpenPose order): the palm frame
(`palm_frame`: along = wrist to middle knuckle, across = index to little knuckle, normal =
out of the palm), the hand's size (`hand_length`, the wrist-to-middle-tip bone chain, which
does not shrink when the fingers curl). A held object sits on the palm side, at least its
own half-thickness plus the palm's above the palm, and as high as the grasp point (between
the thumb tip and the fingers' middle phalanges) when the fingers close around something;
cylinders and pens lie across the palm, phones along it. An object "in front" lies on the
line from the camera to a random keypoint, between the two.

`draw_held_object(rng, keypoints, front_prob)` makes every draw in a fixed order; the engine
gives it its own rng stream, so turning objects on changes no other draw of a sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from training.render import edge_neighbours
from training.synth.background import smooth_noise

KINDS = ("cup", "phone", "ball", "pen")
KIND_PROBS = (0.35, 0.25, 0.2, 0.2)
ALBEDO_SIZE = 64  # side of an object's albedo map
PALM_HALF_THICKNESS = 0.065  # of the hand length (~1.2 cm): the palm's skin above its bones
SEGMENTS = 32  # around cylinders and spheres
FRONT_SCALE = 0.5  # an object in front of the hand, sized against the hand's length
FRONT_MIN_DEPTH = 0.7  # of the hand's nearest keypoint's depth: never closer to the camera


@dataclass
class ObjectMesh:
    """vertices (V, 3), normals (V, 3) unit outward, uvs (V, 2), faces (F, 3) int64 and
    welded (F, 3) int64: the same faces over position-unique vertex ids."""

    vertices: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray
    welded: np.ndarray


@dataclass
class HeldObject:
    """One sample's object, ready to rasterize beside the hand.

    Attributes:
        kind: one of `KINDS`; placement: "grasp" or "front".
        vertices: (1, Vo, 3) float32 camera frame; normals: (1, Vo, 3) unit.
        faces: (Fo, 3) long own vertex ids; neighbours: (Fo, 3, 2) `edge_neighbours` of the
            welded faces (own ids).
        uv_corners: (1, Fo, 3, 2) per face corner; albedo: (ALBEDO_SIZE, ALBEDO_SIZE, 3).
        specular, shininess: the material's sheen (replacing the skin's in the lighting).
    """

    kind: str
    placement: str
    vertices: torch.Tensor
    normals: torch.Tensor
    faces: torch.Tensor
    neighbours: torch.Tensor
    uv_corners: torch.Tensor
    albedo: np.ndarray
    specular: float
    shininess: float


# -- meshes -----------------------------------------------------------------------------------


def weld(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) faces re-indexed so vertices at the same position share one id (the first
    vertex there)."""
    _, first, inverse = np.unique(
        np.round(vertices, 9), axis=0, return_index=True, return_inverse=True
    )
    return first[inverse.reshape(-1)][faces]


def _mesh(vertices, normals, uvs, faces) -> ObjectMesh:
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    tri = v[f]
    keep = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) > 1e-12
    f = f[keep]  # the poles' zero-area triangles
    return ObjectMesh(
        v, np.asarray(normals, np.float64), np.asarray(uvs, np.float64), f, weld(v, f)
    )


def cylinder(radius: float, height: float, segments: int = SEGMENTS) -> ObjectMesh:
    """A closed cylinder about z, z in [-height/2, height/2]; u around, v up the side, the
    caps at v = 0 and 1."""
    s1 = segments + 1  # the seam column twice, for the UVs
    phi = 2 * np.pi * np.arange(s1) / segments
    ring = np.stack([np.cos(phi), np.sin(phi), np.zeros(s1)], 1)
    h = height / 2
    u = np.arange(s1) / segments
    verts, normals, uvs, faces = [], [], [], []
    for z, v in ((-h, 0.0), (h, 1.0)):  # side: bottom ring 0..s1-1, top ring s1..2 s1-1
        verts.append(ring * radius + [0.0, 0.0, z])
        normals.append(ring)
        uvs.append(np.stack([u, np.full(s1, v)], 1))
    i = np.arange(segments)
    faces += [np.stack([i, i + 1, i + 1 + s1], 1), np.stack([i, i + 1 + s1, i + s1], 1)]
    for z, v, sign in ((-h, 0.0, -1.0), (h, 1.0, 1.0)):  # caps: a centre and its own ring
        base = sum(len(x) for x in verts)
        verts.append(np.vstack([[0.0, 0.0, z], ring * radius + [0.0, 0.0, z]]))
        normals.append(np.tile([0.0, 0.0, sign], (s1 + 1, 1)))
        uvs.append(np.vstack([[0.5, v], np.stack([u, np.full(s1, v)], 1)]))
        a, b = base + 1 + i, base + 2 + i
        faces.append(
            np.stack(
                [np.full(segments, base), a, b] if sign > 0 else [np.full(segments, base), b, a], 1
            )
        )
    return _mesh(np.vstack(verts), np.vstack(normals), np.vstack(uvs), np.vstack(faces))


def sphere(radius: float, rings: int = SEGMENTS // 2, segments: int = SEGMENTS) -> ObjectMesh:
    """A UV sphere; u around z, v from the bottom pole (0) to the top (1)."""
    theta = np.pi * np.arange(rings + 1) / rings  # from the top pole down
    phi = 2 * np.pi * np.arange(segments + 1) / segments
    t, p = np.meshgrid(theta, phi, indexing="ij")
    unit = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    uvs = np.stack([p / (2 * np.pi), 1.0 - t / np.pi], -1).reshape(-1, 2)
    s1 = segments + 1
    j, i = np.meshgrid(np.arange(rings), np.arange(segments), indexing="ij")
    a, b = (j * s1 + i).ravel(), (j * s1 + i + 1).ravel()
    c, d = b + s1, a + s1
    faces = np.vstack([np.stack([a, d, c], 1), np.stack([a, c, b], 1)])
    return _mesh(unit * radius, unit, uvs, faces)


def box(size: tuple[float, float, float]) -> ObjectMesh:
    """A box of sides `size` (x, y, z), flat-shaded (4 own vertices per side). Side k of
    (+x, +y, +z, -x, -y, -z) takes cell (k % 3, k // 3) of a 3 x 2 grid of the UV square,
    so the + sides and the - sides can differ (a phone's screen and its back)."""
    half = np.asarray(size, np.float64) / 2
    eye = np.eye(3)
    verts, normals, uvs, faces = [], [], [], []
    for k in range(6):
        axis, sign = k % 3, 1.0 if k < 3 else -1.0
        u_ax, v_ax = eye[(axis + 1) % 3], eye[(axis + 2) % 3]  # u x v = +axis
        if sign < 0:
            u_ax, v_ax = v_ax, u_ax
        centre = sign * eye[axis] * half[axis]
        hu, hv = half @ np.abs(u_ax), half @ np.abs(v_ax)
        corners = [
            centre + (2 * a - 1) * hu * u_ax + (2 * b - 1) * hv * v_ax
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1))
        ]
        base = 4 * k
        verts += corners
        normals += [sign * eye[axis]] * 4
        col, row = k % 3, k // 3
        uvs += [
            [(col + 0.05 + 0.9 * a) / 3, (row + 0.05 + 0.9 * b) / 2]
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1))
        ]
        faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return _mesh(np.array(verts), np.array(normals), np.array(uvs), np.array(faces))


# -- the hand's frame -------------------------------------------------------------------------


def palm_frame(keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Palm centre (3,) and axes (3, 3), rows along / across / normal (out of the palm), of a
    right hand's (21, 3) keypoints."""
    mcps = keypoints[[5, 9, 13, 17]]
    along = keypoints[9] - keypoints[0]
    along /= np.linalg.norm(along)
    across = keypoints[17] - keypoints[5]
    across -= (across @ along) * along
    across /= np.linalg.norm(across)
    centre = 0.35 * keypoints[0] + 0.65 * mcps.mean(0)
    return centre, np.stack([along, across, np.cross(along, across)])


def hand_length(keypoints: np.ndarray) -> float:
    """Wrist to middle fingertip along the bones (m): the same open or closed."""
    chain = keypoints[[0, 9, 10, 11, 12]]
    return float(np.linalg.norm(np.diff(chain, axis=0), axis=1).sum())


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: `v` (3,) rotated by `angle` about unit `axis` (3,)."""
    return (
        v * np.cos(angle)
        + np.cross(axis, v) * np.sin(angle)
        + axis * (axis @ v) * (1 - np.cos(angle))
    )


def _frame(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose columns are x, y, z with z along `z`, x towards `x_hint`."""
    z = z / np.linalg.norm(z)
    x = x_hint - (x_hint @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], 1)


# -- drawing one object -----------------------------------------------------------------------


def object_mesh(rng: np.random.Generator, kind: str, length: float) -> tuple[ObjectMesh, float]:
    """The kind's mesh sized from the hand `length` (m), and its half-extent along its own
    local z for cylinders and pens, its half-thickness for phones, its radius for balls:
    how far its centre must stay from the palm's surface."""
    if kind == "cup":  # cups, bottles, cans
        r = rng.uniform(0.14, 0.24) * length
        return cylinder(r, rng.uniform(0.45, 1.1) * length), r
    if kind == "pen":  # pens, handles, tool grips
        r = rng.uniform(0.02, 0.05) * length
        return cylinder(r, rng.uniform(0.6, 1.1) * length, 16), r
    if kind == "phone":  # phones, books, boxes: z is the thickness
        t = rng.uniform(0.04, 0.15) * length
        return box((rng.uniform(0.35, 0.6) * length, rng.uniform(0.55, 0.95) * length, t)), t / 2
    r = rng.uniform(0.15, 0.32) * length  # balls, fruit
    return sphere(r), r


def grasp_pose(
    rng: np.random.Generator, kind: str, keypoints: np.ndarray, length: float, clearance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (3, 3) object -> camera and centre (3,) of an object held in the hand."""
    centre, (along, across, normal) = palm_frame(keypoints)
    middles = (keypoints[[6, 10, 14]] + keypoints[[7, 11, 15]]) / 2
    grasp = (keypoints[4] + middles.mean(0)) / 2  # between the thumb tip and the fingers
    above = max(clearance + PALM_HALF_THICKNESS * length, float((grasp - centre) @ normal))
    spin = rng.uniform(-1.0, 1.0)
    if kind == "phone":  # flat on the palm, its long side along the fingers, turned a little
        rot = _frame(normal, _rotate(across, normal, np.radians(30.0) * spin))
        shift = rng.uniform(0.05, 0.3) * length
    else:  # across the palm, tilted, where fingers wrap around it
        axis = _rotate(across, normal, np.radians(25.0 if kind == "cup" else 45.0) * spin)
        axis = _rotate(axis, along, np.radians(rng.uniform(-15.0, 15.0)))
        rot = _frame(axis, normal)
        shift = rng.uniform(0.0, 0.2) * length
    inplane = grasp - centre - ((grasp - centre) @ normal) * normal
    side = rng.uniform(-0.1, 0.1) * length
    if kind == "pen":  # a pen sits in the grasp itself
        return rot, grasp + normal * clearance * 0.5 + across * side
    return rot, centre + 0.5 * inplane + along * shift + across * side + normal * above


def front_pose(
    rng: np.random.Generator, keypoints: np.ndarray, extent: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (3, 3) and centre (3,) of an object between the camera and a random keypoint,
    at least its own `extent` (m, its largest half-size) in front of the hand."""
    target = keypoints[int(rng.integers(21))] + rng.normal(0.0, 0.01, 3)
    q = rng.normal(size=4)  # a uniformly random rotation
    rot = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    nearest = float(keypoints[:, 2].min())
    gap = extent + rng.uniform(0.01, 0.1)
    # Not much nearer the camera than the hand (it would fill the photo).
    depth = max(nearest - gap, FRONT_MIN_DEPTH * nearest, extent + 0.02)
    return rot, target * (depth / target[2])


def object_albedo(rng: np.random.Generator, size: int = ALBEDO_SIZE) -> np.ndarray:
    """(size, size, 3) float32: plain, two-tone (split across the map's rows: a label band,
    a cap, a phone's screen) or procedural noise (wood, marble, print)."""

    def colour() -> np.ndarray:
        hue, sat, val = rng.random(), rng.uniform(0.0, 0.9), rng.uniform(0.12, 0.95)
        k = (np.array([5.0, 3.0, 1.0]) + hue * 6) % 6
        return val * (1 - sat * np.clip(np.minimum(k, 4 - k), 0, 1))

    style = rng.choice(3, p=[0.45, 0.3, 0.25])
    a, b = colour(), colour()
    cells = int(rng.integers(2, 12))
    noise = smooth_noise(rng, size, cells, 1)
    if style == 0:
        out = np.broadcast_to(a, (size, size, 3)) * (1.0 + 0.06 * (noise - 0.5))
    elif style == 1:
        lo, hi = np.sort(rng.uniform(0.0, 1.0, 2))
        rows = (np.arange(size) + 0.5) / size
        band = ((rows >= lo) & (rows <= hi))[:, None, None]
        out = np.where(band, b, a) * (1.0 + 0.06 * (noise - 0.5))
    else:
        t = np.clip((noise - 0.5) * rng.uniform(1.0, 3.0) + 0.5, 0.0, 1.0)
        out = a * (1 - t) + b * t
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def draw_held_object(
    rng: np.random.Generator, keypoints: np.ndarray, front_prob: float
) -> HeldObject:
    """One object for a right hand's camera-frame keypoints (21, 3): held in its grasp, or
    with `front_prob` in front of it. The same draws, in the same order, every call."""
    kind = KINDS[int(rng.choice(len(KINDS), p=KIND_PROBS))]
    front = rng.random() < front_prob
    length = hand_length(keypoints)
    # In front, nearer the camera, an object looks larger than in the hand: a smaller one
    # covers about as much of the hand as a held one does.
    mesh, clearance = object_mesh(rng, kind, length * (FRONT_SCALE if front else 1.0))
    if front:
        extent = float(np.abs(mesh.vertices).max())
        rot, centre = front_pose(rng, keypoints, extent)
    else:
        rot, centre = grasp_pose(rng, kind, keypoints, length, clearance)
    albedo = object_albedo(rng)
    specular, shininess = rng.uniform(0.03, 0.5), rng.uniform(8.0, 80.0)
    return place(
        mesh,
        rot,
        centre,
        albedo,
        kind,
        "front" if front else "grasp",
        float(specular),
        float(shininess),
    )


def place(
    mesh: ObjectMesh,
    rotation: np.ndarray,
    centre: np.ndarray,
    albedo: np.ndarray,
    kind: str = "box",
    placement: str = "front",
    specular: float = 0.1,
    shininess: float = 20.0,
) -> HeldObject:
    """`mesh` moved into the camera frame (object -> camera `rotation` (3, 3), `centre` (3,)),
    with its albedo map (S, S, 3) and material, ready for the engine's `render`."""
    f32 = lambda a: torch.as_tensor(np.asarray(a, np.float32))  # noqa: E731
    return HeldObject(
        kind=kind,
        placement=placement,
        vertices=f32(mesh.vertices @ rotation.T + centre)[None],
        normals=f32(mesh.normals @ rotation.T)[None],
        faces=torch.as_tensor(mesh.faces),
        neighbours=edge_neighbours(torch.as_tensor(mesh.welded)),
        uv_corners=f32(mesh.uvs[mesh.faces])[None],
        albedo=np.asarray(albedo, np.float32),
        specular=specular,
        shininess=shininess,
    )
