"""Back-projection P(I, M, c) in numpy: one (UV, RGB) sample per visible pixel of a posed mesh.

The torch-free twin of `training.render.back_project` (same samples, same row-major order):
rasterize the mesh in the image's OpenCV camera, interpolate the per-corner UVs (u right,
v up) at each visible pixel centre (+0.5), and take that pixel's colour. `erode` drops pixels
within that many pixels of the silhouette, where colours mix hand and background.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handtex.raster import interpolate_at, project, rasterize


@dataclass
class UVSamples:
    """One image's sample set.

    Attributes:
        uv: (L, 2) texture coordinates.
        rgb: (L, 3) image colours.
        pixel: (L, 2) (x, y) pixel-centre coordinates.
    """

    uv: np.ndarray
    rgb: np.ndarray
    pixel: np.ndarray


def background_distance(face_id: np.ndarray) -> np.ndarray:
    """(H, W) float32 Chebyshev distance from each pixel to the nearest background pixel
    (0 on background, 1 on the silhouette's edge; outside the image counts as foreground,
    as in the torch version, so a mesh filling the image is not eroded at its border).

    One pass gives every erosion at once: `visible_mask(face_id, e)` is `distance > e`."""
    import cv2  # OpenCV's chessboard distance transform is exact for DIST_C

    return cv2.distanceTransform((np.asarray(face_id) >= 0).astype(np.uint8), cv2.DIST_C, 3)


def visible_mask(face_id: np.ndarray, erode: int = 0) -> np.ndarray:
    """(H, W) visible pixels farther than `erode` (Chebyshev) from the background; outside
    the image counts as foreground, as in the torch version."""
    if erode <= 0:
        return np.asarray(face_id) >= 0
    return background_distance(face_id) > erode


def back_project(
    image: np.ndarray,
    verts_cam: np.ndarray,
    faces: np.ndarray,
    intrinsics: np.ndarray,
    uvs: np.ndarray,
    faces_uv: np.ndarray,
    *,
    erode: int = 0,
    cull_backfaces: bool = False,
) -> UVSamples:
    """Sample the image colour under every visible pixel of the posed mesh.

    Args:
        image: (H, W, 3) RGB (float or uint8; returned as given).
        verts_cam: (V, 3) camera-frame vertices; faces: (F, 3); intrinsics: (3, 3).
        uvs: (Vt, 2); faces_uv: (F, 3) per-corner ids into `uvs`.
        erode: drop pixels within this many pixels of the silhouette.
        cull_backfaces: see only the mesh's outside (`handtex.raster.rasterize`): what the
            service does on photos, where an open wrist shows the forearm, not the inside.
    Returns:
        `UVSamples` with L = number of kept pixels, in row-major order.
    """
    height, width = image.shape[:2]
    frags = rasterize(
        project(verts_cam, intrinsics), faces, (height, width), cull_backfaces=cull_backfaces
    )
    ys, xs = np.nonzero(visible_mask(frags.face_id, erode))
    uv = interpolate_at(np.asarray(uvs)[np.asarray(faces_uv)], frags.face_id, frags.bary, ys, xs)
    return UVSamples(uv=uv, rgb=image[ys, xs], pixel=np.stack([xs, ys], axis=1) + 0.5)
