"""Kinematic samples and the landmark noise model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from handtex.assets import load_asset
from training.keypoints.data import CameraConfig, KinematicSampler, ray_rotations
from training.keypoints.noise import KEYPOINT_LEVEL, NoiseConfig, corrupt, definition_offset


@pytest.fixture(scope="module")
def sampler():
    return KinematicSampler(load_asset(), NoiseConfig(), CameraConfig())


def test_batch_is_a_function_of_the_rng_seed(sampler):
    a = sampler.batch(np.random.default_rng([0, 5]), 8)
    b = sampler.batch(np.random.default_rng([0, 5]), 8)
    c = sampler.batch(np.random.default_rng([0, 6]), 8)
    assert a["vertices"] is None  # training batches skip the skinning
    for key in a.keys() - {"vertices"}:
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["keypoints_2d"], c["keypoints_2d"])


def test_shapes_frames_and_the_camera():
    cam = CameraConfig(target_frame="camera")
    b = KinematicSampler(load_asset(), NoiseConfig(), cam).batch(
        np.random.default_rng(1), 16, vertices=True
    )
    assert b["keypoints_2d"].shape == (16, 21, 2) and b["world_landmarks"].shape == (16, 21, 3)
    assert b["vertices"].shape == (16, 1609, 3)
    assert torch.all(b["keypoints_3d"][:, 0] == 0)  # hand frame: wrist at the origin
    assert torch.allclose(b["world_landmarks"].mean(1), torch.zeros(16, 3), atol=1e-6)
    # the clean 2D keypoints are the 3D ones through the pinhole, inside the image
    p = b["keypoints_3d"] + b["cam_t"][:, None]
    px = p[..., :2] / p[..., 2:] * b["focal"][:, None, None] + b["image_size"][:, None] / 2
    assert torch.allclose(px, b["keypoints_2d_clean"], atol=1e-3)
    assert torch.all(p[..., 2] > 0)
    inside = (px > -0.05 * b["image_size"][:, None]) & (px < 1.05 * b["image_size"][:, None])
    assert inside.float().mean() > 0.97


def test_noiseless_inputs_are_the_offset_truth():
    asset = load_asset()
    off = [[0.0, 0.0, 0.0]] * 21
    off[5] = [1.0, 2.0, 3.0]  # index MCP only
    s = KinematicSampler(asset, NoiseConfig(offset_mm=off), CameraConfig())
    b = s.batch(np.random.default_rng(2), 4, noisy=False)
    want = b["keypoints_3d"] + definition_offset(s.noise, b["global_orient"])
    want = want - want.mean(1, keepdim=True)
    assert torch.allclose(b["world_landmarks"], want, atol=1e-6)
    w, k = b["world_landmarks"], b["keypoints_3d"]
    shift = (w[:, 5] - w[:, 0]) - (k[:, 5] - k[:, 0])
    # the offset turns with the hand: its length is the same in every sample
    assert torch.allclose(shift.norm(dim=-1), torch.full((4,), np.sqrt(14) / 1000), atol=1e-6)


def test_noise_statistics_follow_the_config():
    cfg = NoiseConfig(
        sigma_2d=[0.01, 0.02, 0.03, 0.04, 0.05],
        hand_scale_log_std=0.0,
        outlier_rate=0.0,
        finger_outlier_rate=0.0,
        world_sigma_mm=4.0,
        world_scale_mean=0.8,
        world_scale_log_std=0.0,
        clean_prob=0.0,
    )
    gen = torch.Generator().manual_seed(0)
    n = 4000
    g2 = torch.Generator().manual_seed(1)
    kp = torch.rand(n, 21, 2, generator=g2) * 100.0
    kp[:, 0] = 0.0
    kp[:, 1] = 100.0  # the box side is exactly 100 px
    world = torch.randn(n, 21, 3, generator=g2) * 0.03
    noisy, noisy_world = corrupt(cfg, gen, kp, world)
    err = (noisy - kp) / 100.0
    for level in range(5):
        sd = err[:, torch.as_tensor(KEYPOINT_LEVEL == level)].std().item()
        assert abs(sd - cfg.sigma_2d[level]) < 0.1 * cfg.sigma_2d[level]
    centre = world.mean(1, keepdim=True)
    resid = noisy_world - (centre + 0.8 * (world - centre))
    assert abs(resid.std().item() - 0.004) < 0.0004


def test_ray_frame_is_the_camera_frame_turned_to_the_hand():
    asset = load_asset()
    rng = lambda: np.random.default_rng(3)  # noqa: E731
    cam = KinematicSampler(asset, NoiseConfig(), CameraConfig(target_frame="camera"))
    ray = KinematicSampler(asset, NoiseConfig(), CameraConfig(target_frame="ray"))
    a, b = cam.batch(rng(), 8, noisy=False), ray.batch(rng(), 8, noisy=False)
    assert torch.equal(a["keypoints_2d"], b["keypoints_2d"])  # the photo is the same
    # the rotation that takes camera-frame keypoints to ray-frame ones turns z to the hand
    centre = a["keypoints_3d"].amin(1) / 2 + a["keypoints_3d"].amax(1) / 2 + a["cam_t"]
    r = ray_rotations(centre)
    assert torch.allclose(b["keypoints_3d"], a["keypoints_3d"] @ r, atol=1e-6)
    assert torch.allclose(
        b["global_orient"], r.transpose(1, 2)[:, None] @ a["global_orient"], atol=1e-6
    )
    d = centre / centre.norm(dim=-1, keepdim=True)
    assert torch.allclose(r[:, :, 2], d, atol=1e-6)


def test_the_pose_neutral_reaches_the_prior_and_the_stage_config():
    """`pose_neutral` holds the sampler's joint ranges about the straight finger (the fit's
    bounds) or the curled rest pose, and the keypoint stage's config carries it."""
    from training.config import from_dict
    from training.stages.keypoints import DataConfig

    asset = load_asset()
    rest = KinematicSampler(asset, NoiseConfig(), CameraConfig())
    straight = KinematicSampler(asset, NoiseConfig(), CameraConfig(), pose_neutral="straight")
    assert rest.prior.neutral is None  # the rest pose: the ranges about zero
    assert straight.prior.neutral is not None and np.abs(straight.prior.neutral).max() > 0.1
    assert not np.allclose(rest.prior.limits, straight.prior.limits)
    angles = np.stack([straight.prior.sample_angles(np.random.default_rng(i)) for i in range(50)])
    lo, hi = straight.prior.limits[..., 0], straight.prior.limits[..., 1]
    assert np.all(angles >= lo - 1e-9) and np.all(angles <= hi + 1e-9)
    assert DataConfig().pose_neutral == "rest"  # the committed regressor's data
    configured = KinematicSampler.from_config(from_dict(DataConfig, {"pose_neutral": "straight"}))
    np.testing.assert_array_equal(configured.prior.limits, straight.prior.limits)
    np.testing.assert_array_equal(
        KinematicSampler.from_config(DataConfig(), asset).prior.limits, rest.prior.limits
    )
    with pytest.raises(ValueError, match="straight"):
        KinematicSampler(asset, NoiseConfig(), CameraConfig(), pose_neutral="flat")
