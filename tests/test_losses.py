"""HaMeR's BaseNet losses on hand-computed cases."""

from __future__ import annotations

import torch

from training.losses import LossWeights, keypoint_2d_loss, keypoint_3d_loss, parameter_loss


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
        0.05, 0.01, 0.001, 0.001, 0.0005)  # fmt: skip
