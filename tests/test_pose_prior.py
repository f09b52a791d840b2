"""Pose and shape priors: anatomical limits hold, frames are proper, views as described."""

import numpy as np
import torch

from handtex.assets import load_asset
from handtex.pose_prior import PosePrior, sample_betas, sample_global_orient
from training.hand import HandLayer


def test_frames_are_orthonormal_and_flexion_curls_towards_the_palm():
    asset = load_asset()
    prior = PosePrior.from_asset(asset)
    for f in prior.frames:
        np.testing.assert_allclose(f.T @ f, np.eye(3), atol=1e-6)
    # Flex every MCP of the four fingers: fingertips move towards the palm (+y).
    ang = np.zeros((15, 3))
    ang[[0, 3, 6, 9], 0] = np.deg2rad(60)
    layer = HandLayer(asset)
    hp = torch.tensor(prior.angles_to_axis_angle(ang).reshape(1, -1), dtype=torch.float32)
    bent = layer(torch.zeros(1, 3), hp).keypoints[0].numpy()
    flat = layer(torch.zeros(1, 3), torch.zeros(1, 45)).keypoints[0].numpy()
    for tip in (8, 12, 16, 20):
        assert bent[tip, 1] - flat[tip, 1] > 0.03


def test_sampled_angles_respect_the_limits():
    prior = PosePrior.from_asset(load_asset())
    rng = np.random.default_rng(0)
    angles = np.stack([prior.sample_angles(rng) for _ in range(300)])
    lo, hi = prior.limits[..., 0], prior.limits[..., 1]
    assert (angles >= lo - 1e-12).all() and (angles <= hi + 1e-12).all()
    # The prior covers the range: the PIP flexion of the index reaches both ends.
    assert angles[:, 1, 0].min() < np.deg2rad(15) and angles[:, 1, 0].max() > np.deg2rad(80)


def test_betas_and_global_orient():
    rng = np.random.default_rng(1)
    b = np.stack([sample_betas(rng) for _ in range(500)])
    assert np.abs(b).max() <= 3.0 and abs(b.std() - 1.0) < 0.1
    go = np.stack([sample_global_orient(rng, egocentric_prob=1.0) for _ in range(100)])
    from scipy.spatial.transform import Rotation

    palm = Rotation.from_rotvec(go).apply([0.0, 1.0, 0.0])
    fingers = Rotation.from_rotvec(go).apply([1.0, 0.0, 0.0])
    # Egocentric: palm away from the camera (+z), fingers upward in the image (-y) mostly.
    assert (palm[:, 2] > 0).mean() > 0.9 and (fingers[:, 1] < 0).mean() > 0.8


def test_angles_to_rotmats_composes_twist_abduction_flexion_and_inverts():
    from scipy.spatial.transform import Rotation

    prior = PosePrior.from_asset(load_asset())
    rng = np.random.default_rng(3)
    angles = np.stack([prior.sample_angles(rng) for _ in range(20)])
    r = prior.angles_to_rotmats(angles)
    f = prior.frames
    for j in (0, 5, 12):  # index MCP, middle DIP, thumb CMC: explicit composition
        ref = (
            Rotation.from_rotvec(f[j][:, 0] * angles[:, j, 0:1])
            * Rotation.from_rotvec(f[j][:, 1] * angles[:, j, 1:2])
            * Rotation.from_rotvec(f[j][:, 2] * angles[:, j, 2:3])
        ).as_matrix()
        np.testing.assert_allclose(r[:, j], ref, atol=1e-12)
    np.testing.assert_allclose(prior.rotmats_to_angles(r), angles, atol=1e-10)
    # Bone-direction IK: the direction a pose gives its bone is undone to (flex, abd).
    no_twist = angles.copy()
    no_twist[..., 2] = 0.0
    bones = np.einsum("bjrc,jc->bjr", prior.angles_to_rotmats(no_twist), -prior.bases[:, :, 2])
    np.testing.assert_allclose(prior.bone_direction_angles(bones), no_twist[..., :2], atol=1e-10)
