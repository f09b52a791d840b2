"""HaMeR's BaseNet losses on hand-computed cases."""

from __future__ import annotations

import torch

from handtex.camera import FOCAL_LENGTH, perspective_projection, weak_perspective_to_translation
from training.losses import (
    LossWeights,
    camera_loss,
    fit_weak_perspective,
    keypoint_2d_loss,
    keypoint_3d_loss,
    parameter_loss,
)


def test_keypoint_2d_is_confidence_weighted_l1_on_normalised_crop():
    pred = torch.zeros(1, 2, 2)
    gt = torch.tensor([[[25.6, -12.8, 1.0], [256.0, 256.0, 0.0]]])  # 2nd joint unlabelled
    # (0.1 + 0.05) per sample, crop 256
    assert torch.isclose(keypoint_2d_loss(pred, gt), torch.tensor(0.15))


def test_keypoint_2d_is_a_batch_mean():
    pred = torch.zeros(2, 1, 2)
    gt = torch.tensor([[[25.6, 0.0, 1.0]], [[0.0, 0.0, 1.0]]])
    assert torch.isclose(keypoint_2d_loss(pred, gt), torch.tensor(0.05))


def test_keypoint_3d_is_root_relative():
    gt = torch.zeros(1, 3, 4)
    gt[..., 3] = 1.0
    gt[0, 1, :3] = torch.tensor([0.1, 0.0, 0.0])
    pred = gt[..., :3] + 5.0  # a global offset costs nothing
    assert keypoint_3d_loss(pred, gt).abs() < 1e-6
    pred[0, 2, 1] += 0.02  # one joint 2 cm off in y
    assert torch.isclose(keypoint_3d_loss(pred, gt), torch.tensor(0.02))


def test_keypoint_3d_ignores_unconfident_joints():
    gt = torch.zeros(1, 2, 4)
    gt[0, 0, 3] = 1.0
    pred = torch.zeros(1, 2, 3)
    pred[0, 1] = 1.0
    assert keypoint_3d_loss(pred, gt) == 0


def test_parameter_loss_only_where_ground_truth_exists():
    pred, gt = torch.ones(2, 3), torch.zeros(2, 3)
    has = torch.tensor([True, False])
    assert torch.isclose(parameter_loss(pred, gt, has), torch.tensor(1.5))  # (3 + 0) / 2


def test_default_weights_are_hamers():
    w = LossWeights()
    assert (w.keypoints_3d, w.keypoints_2d, w.global_orient, w.hand_pose, w.betas) == (
        0.05,
        0.01,
        0.001,
        0.001,
        0.0005,
    )
    assert w.camera == 0.0  # ours, off unless a config asks (HaMeR has no camera term)


def _project(joints, cam):
    t = weak_perspective_to_translation(cam)
    kp = perspective_projection(joints + t[:, None], FOCAL_LENGTH, torch.tensor([128.0, 128.0]))
    return torch.cat([kp, torch.ones_like(kp[..., :1])], -1)


def test_fit_weak_perspective_recovers_the_camera_that_projected_the_keypoints():
    torch.manual_seed(0)
    joints = 0.08 * torch.randn(3, 21, 3)
    joints = joints - joints[:, :1]
    cam = torch.tensor([[5.0, 0.02, -0.03], [8.0, -0.05, 0.0], [3.0, 0.0, 0.1]])
    fitted = fit_weak_perspective(joints, _project(joints, cam))
    # exact up to the perspective term: depth spread / tz, 8 cm / 4.9 m at s = 8
    torch.testing.assert_close(fitted, cam, atol=2e-3, rtol=3e-2)


def test_fit_weak_perspective_ignores_unconfident_keypoints():
    torch.manual_seed(1)
    joints = 0.08 * torch.randn(1, 21, 3)
    cam = torch.tensor([[6.0, 0.01, 0.02]])
    gt = _project(joints, cam)
    gt[0, :5, :2] += 500.0  # wild outliers...
    gt[0, :5, 2] = 0.0  # ...with no confidence
    torch.testing.assert_close(fit_weak_perspective(joints, gt), cam, atol=2e-3, rtol=2e-2)


def test_camera_loss_is_log_scale_plus_normalised_shift():
    joints = torch.zeros(1, 21, 3)
    joints[0, 1:, 0] = torch.linspace(-0.1, 0.1, 20)
    joints[0, 1:, 1] = torch.linspace(0.05, -0.05, 20)
    true = torch.tensor([[5.0, 0.0, 0.0]])
    gt_2d = _project(joints, true)
    gt_3d = torch.cat([joints, torch.ones_like(joints[..., :1])], -1)
    assert camera_loss(true, joints, gt_2d, gt_3d) < 5e-3
    double = camera_loss(torch.tensor([[10.0, 0.0, 0.0]]), joints, gt_2d, gt_3d)
    assert abs(double.item() - torch.log(torch.tensor(2.0)).item()) < 1e-2
    shifted = camera_loss(torch.tensor([[5.0, 0.02, 0.0]]), joints, gt_2d, gt_3d)
    assert abs(shifted.item() - 0.5 * 5.0 * 0.02) < 5e-3  # 0.05 of the crop side
