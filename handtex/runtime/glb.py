"""A reconstruction as a textured glTF binary (GLB), written by trimesh.

glTF wants one UV per vertex, so vertices are split where the asset's UV seams put several
UV points on one position (each distinct (vertex, uv) corner pair becomes a vertex). glTF's
frame is y up, z towards the viewer; ours is OpenCV's (y down, z forward), so positions are
turned 180 degrees about x, (x, y, z) -> (x, -y, -z): a rotation, so faces keep their
outward winding and a viewer's default camera looks at the hand as the photo did. The
texture is the completed UV texture (row 0 at v = 1, which is glTF's image orientation
after trimesh's v flip).
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

OPENCV_TO_GLTF = np.diag([1.0, -1.0, -1.0])


def split_seams(
    faces: np.ndarray, faces_uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-corner (vertex, uv) ids (F, 3) each -> (vertex ids (N,), uv ids (N,), faces (F, 3))
    of a mesh with one UV per vertex: N distinct corner pairs, faces indexing them."""
    pairs = np.stack([np.asarray(faces).reshape(-1), np.asarray(faces_uv).reshape(-1)], 1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    return unique[:, 0], unique[:, 1], inverse.reshape(-1, 3)


def textured_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray,
    faces_uv: np.ndarray,
    texture: np.ndarray,
):
    """A trimesh.Trimesh in glTF's frame with one UV per vertex and the texture attached.

    Args:
        vertices: (V, 3) OpenCV camera frame, metres. faces, faces_uv: (F, 3).
        uvs: (Vt, 2) v up. texture: (T, T, 3) float in [0, 1] (or uint8).
    """
    import trimesh

    vid, tid, split_faces = split_seams(faces, faces_uv)
    tex = np.asarray(texture)
    if tex.dtype != np.uint8:
        tex = np.round(np.clip(tex, 0.0, 1.0) * 255.0).astype(np.uint8)
    visual = trimesh.visual.TextureVisuals(uv=np.asarray(uvs)[tid], image=Image.fromarray(tex))
    mesh = trimesh.Trimesh(
        vertices=np.asarray(vertices, np.float64)[vid] @ OPENCV_TO_GLTF.T,
        faces=split_faces,
        visual=visual,
        process=False,
        validate=False,
    )
    return mesh


def reconstruction_glb(
    vertices: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray,
    faces_uv: np.ndarray,
    texture: np.ndarray,
) -> bytes:
    """GLB bytes of one textured mesh (`textured_mesh`'s arguments)."""
    buffer = io.BytesIO()
    textured_mesh(vertices, faces, uvs, faces_uv, texture).export(buffer, file_type="glb")
    return buffer.getvalue()


def hands_glb(meshes: list[tuple[str, tuple]]) -> bytes:
    """GLB bytes of a scene with one textured mesh per hand, all in the photo's camera frame.

    Args:
        meshes: (name, `textured_mesh` arguments) per hand, e.g. ("hand_0_right", (...)).
    """
    import trimesh

    scene = trimesh.Scene()
    for name, args in meshes:
        scene.add_geometry(textured_mesh(*args), node_name=name, geom_name=name)
    buffer = io.BytesIO()
    scene.export(buffer, file_type="glb")
    return buffer.getvalue()
