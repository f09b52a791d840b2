"""Left-hand mirroring: involutions, consistency between representations, both array types."""

import numpy as np
import torch

from handtex.mirror import (
    mirror_axis_angle,
    mirror_faces,
    mirror_keypoints_2d,
    mirror_points,
    mirror_rotmat,
)
from training.rotations import axis_angle_to_matrix


def test_mirroring_round_trips():
    rng = np.random.default_rng(0)
    p, aa = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    np.testing.assert_array_equal(mirror_points(mirror_points(p)), p)
    np.testing.assert_array_equal(mirror_axis_angle(mirror_axis_angle(aa)), aa)
    kp = rng.uniform(0, 256, size=(21, 2))
    np.testing.assert_allclose(mirror_keypoints_2d(mirror_keypoints_2d(kp, 256), 256), kp)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    np.testing.assert_array_equal(mirror_faces(mirror_faces(faces)), faces)


def test_mirrored_rotation_acts_on_mirrored_points():
    """M R M applied to M p equals M (R p); axis-angle and matrix forms agree."""
    rng = np.random.default_rng(1)
    aa = torch.tensor(rng.normal(size=(5, 3)))
    r = axis_angle_to_matrix(aa)
    p = torch.tensor(rng.normal(size=(5, 3)))
    lhs = (mirror_rotmat(r) @ mirror_points(p)[..., None])[..., 0]
    rhs = mirror_points((r @ p[..., None])[..., 0])
    torch.testing.assert_close(lhs, rhs)
    torch.testing.assert_close(axis_angle_to_matrix(mirror_axis_angle(aa)), mirror_rotmat(r))


def test_mirrored_faces_keep_outward_normals():
    tri = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    m = mirror_points(tri)[mirror_faces(np.array([0, 1, 2]))]
    n_m = np.cross(m[1] - m[0], m[2] - m[0])
    # Reflection alone would give -M n (det M = -1); the flipped winding restores M n.
    np.testing.assert_allclose(n_m, mirror_points(n))
