"""Left hands, as HaMeR handles them: mirror the crop, predict a right hand, un-mirror.

Mirroring is the reflection x -> -x of the camera frame (image: x -> W - x).
A rotation R becomes M R M with M = diag(-1, 1, 1), which is R with the signs of
entries (0,1), (0,2), (1,0), (2,0) flipped; an axis-angle (x, y, z) becomes
(x, -y, -z). Reflection reverses orientation, so faces flip their winding.
Every function is its own inverse and takes numpy arrays or torch tensors.
"""

from __future__ import annotations

import numpy as np

from handtex.array_api import asarray_like

_POINT_SIGN = np.array([-1.0, 1.0, 1.0])
_AXIS_ANGLE_SIGN = np.array([1.0, -1.0, -1.0])
_ROTMAT_SIGN = np.outer(_POINT_SIGN, _POINT_SIGN)


def mirror_points(points):
    """3D points (..., 3): x -> -x."""
    return points * asarray_like(_POINT_SIGN, points)


def mirror_axis_angle(axis_angle):
    """Axis-angle rotations (..., 3) of the mirrored body."""
    return axis_angle * asarray_like(_AXIS_ANGLE_SIGN, axis_angle)


def mirror_rotmat(rotmat):
    """Rotation matrices (..., 3, 3) of the mirrored body: M R M."""
    return rotmat * asarray_like(_ROTMAT_SIGN, rotmat)


def mirror_keypoints_2d(keypoints, image_width: float):
    """Pixel coordinates (..., 2) in an image of width W: x -> W - x (pixel edges at 0 and W)."""
    sign = asarray_like([-1.0, 1.0], keypoints)
    offset = asarray_like([float(image_width), 0.0], keypoints)
    return keypoints * sign + offset


def mirror_faces(faces):
    """Reverse the winding of triangles (F, 3) so normals stay outward after mirroring."""
    return faces[..., [0, 2, 1]]
