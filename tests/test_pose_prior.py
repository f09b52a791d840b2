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


def _bend_degrees(keypoints: np.ndarray, chain: list[int]) -> np.ndarray:
    """Angles (degrees) between consecutive bones along a chain of keypoint ids."""
    bones = np.diff(keypoints[chain], axis=0)
    bones /= np.linalg.norm(bones, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((bones[:-1] * bones[1:]).sum(-1), -1.0, 1.0)))


def test_the_straight_neutral_straightens_the_curled_rest_pose():
    from handtex.hand_layer import forward

    asset = load_asset()
    rest = PosePrior.from_asset(asset)
    straight = PosePrior.from_asset(asset, neutral="straight")
    fingers = [[0, 5, 6, 7, 8], [0, 9, 10, 11, 12], [0, 13, 14, 15, 16], [0, 17, 18, 19, 20]]
    thumb = [2, 3, 4]  # the thumb's MCP, IP and tip (its CMC keeps the rest pose)
    flat = forward(asset, np.eye(3), np.tile(np.eye(3), (15, 1, 1)), np.zeros(10), skin=False)
    posed = forward(
        asset,
        np.eye(3),
        straight.angles_to_rotmats(straight.neutral),
        np.zeros(10),
        skin=False,
    )
    # The asset's rest fingers are curled by several degrees at some joint; the neutral
    # makes every bone continue its parent's.
    assert max(_bend_degrees(flat.keypoints, c).max() for c in fingers) > 5.0
    assert _bend_degrees(flat.keypoints, thumb).max() > 5.0
    for chain in [*fingers, thumb]:
        np.testing.assert_allclose(_bend_degrees(posed.keypoints, chain), 0.0, atol=1e-3)
    # The ranges move with the neutral, which lies inside them; the rest prior is unmoved.
    assert rest.neutral is None
    np.testing.assert_allclose(
        straight.limits - straight.neutral[..., None], rest.limits, atol=1e-12
    )
    lo, hi = straight.limits[..., 0], straight.limits[..., 1]
    assert (straight.neutral >= lo).all() and (straight.neutral <= hi).all()


def test_the_straight_prior_samples_inside_its_limits_and_opens_about_the_neutral():
    asset = load_asset()
    straight = PosePrior.from_asset(asset, neutral="straight", mode_probs=(0.0, 0.0, 1.0))
    rng = np.random.default_rng(3)
    angles = np.stack([straight.sample_angles(rng) for _ in range(300)])
    lo, hi = straight.limits[..., 0], straight.limits[..., 1]
    assert (angles >= lo - 1e-12).all() and (angles <= hi + 1e-12).all()
    # Open hands: the flexions scatter about the straight finger, not the curled rest.
    np.testing.assert_allclose(
        np.median(angles[..., 0], 0), straight.neutral[:, 0], atol=np.deg2rad(3)
    )


def test_an_unknown_neutral_is_refused_with_the_choices():
    import pytest

    with pytest.raises(ValueError, match="rest.*straight"):
        PosePrior.from_asset(load_asset(), neutral="relaxed")
