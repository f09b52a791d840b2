"""BaseNet's losses, as HaMeR defines them (`hamer/models/losses.py`, weights in its config).

- 2D keypoints: L1 on crop coordinates normalised by the crop side (HaMeR's [-0.5, 0.5]
  frame; the offset cancels in a difference), weighted by the ground-truth confidence.
- 3D keypoints: L1 on root-relative keypoints (root = OpenPose 0, the wrist), weighted by
  the ground-truth confidence.
- Parameters: squared error of rotation matrices (global orient, hand pose) and betas, only
  for samples with has_pose / has_betas.
Each term is summed over joints and coordinates like HaMeR's, but averaged over the batch
(HaMeR sums it), so a weight means the same at any batch size; with Adam only the ratios of
the weights matter. Default weights are HaMeR's (KEYPOINTS_3D 0.05, KEYPOINTS_2D 0.01,
GLOBAL_ORIENT 0.001, HAND_POSE 0.001, BETAS 0.0005; no adversarial term here).
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from handtex.camera import CROP_SIZE
from training.rotations import axis_angle_to_matrix

ROOT = 0  # OpenPose wrist


@dataclass
class LossWeights:
    """Weights of the BaseNet terms (HaMeR's defaults)."""

    keypoints_2d: float = 0.01
    keypoints_3d: float = 0.05
    global_orient: float = 0.001
    hand_pose: float = 0.001
    betas: float = 0.0005


def keypoint_2d_loss(pred: Tensor, gt: Tensor, crop_size: int = CROP_SIZE) -> Tensor:
    """pred (B, K, 2) crop pixels, gt (B, K, 3) pixels + confidence -> () batch mean."""
    conf = gt[..., 2:]
    err = (pred - gt[..., :2]).abs() / crop_size
    return (conf * err).sum((1, 2)).mean()


def keypoint_3d_loss(pred: Tensor, gt: Tensor, root: int = ROOT) -> Tensor:
    """pred (B, K, 3), gt (B, K, 4) metres + confidence, both root-relative'd -> ()."""
    conf = gt[..., 3:]
    p = pred - pred[:, root : root + 1]
    g = gt[..., :3] - gt[:, root : root + 1, :3]
    return (conf * (p - g).abs()).sum((1, 2)).mean()


def parameter_loss(pred: Tensor, gt: Tensor, has: Tensor) -> Tensor:
    """Squared error summed per sample, masked by has (B,) bool, batch mean. pred/gt (B, ...)."""
    per = ((pred - gt) ** 2).flatten(1).sum(1)
    return (per * has.to(per)).mean()


def base_loss(out, batch: dict[str, Tensor], w: LossWeights) -> dict[str, Tensor]:
    """L_base for a `RegressorOutput` and a `torch_dataset` batch: {"loss", each term}."""
    b = batch["betas"].shape[0]
    go = axis_angle_to_matrix(batch["global_orient"].reshape(b, 1, 3))
    hp = axis_angle_to_matrix(batch["hand_pose"].reshape(b, 15, 3))
    terms = {
        "keypoints_2d": keypoint_2d_loss(out.keypoints_2d, batch["keypoints_2d"]),
        "keypoints_3d": keypoint_3d_loss(out.joints, batch["keypoints_3d"]),
        "global_orient": parameter_loss(out.global_orient, go, batch["has_pose"]),
        "hand_pose": parameter_loss(out.hand_pose, hp, batch["has_pose"]),
        "betas": parameter_loss(out.betas, batch["betas"], batch["has_betas"]),
    }
    terms["loss"] = sum(getattr(w, k) * v for k, v in terms.items())
    return terms
