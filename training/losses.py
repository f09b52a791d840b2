"""BaseNet's losses, as HaMeR defines them (`hamer/models/losses.py`, weights in its config).

- 2D keypoints: L1 on crop coordinates normalised by the crop side (HaMeR's [-0.5, 0.5]
  frame; the offset cancels in a difference), weighted by the ground-truth confidence.
- 3D keypoints: L1 on root-relative keypoints (root = OpenPose 0, the wrist), weighted by
  the ground-truth confidence.
- Parameters: squared error of rotation matrices (global orient, hand pose) and betas, only
  for samples with has_pose / has_betas.
- Camera (ours, not HaMeR's; weight 0 = off, as HaMeR): L1 between the predicted weak
  perspective and the one that best explains the ground truth (`fit_weak_perspective`:
  least squares of the 2D keypoints against the root-relative 3D ones, hung on the
  predicted root). Why: trained from scratch, the L1 2D term alone is slow to find the
  camera (it first shrinks the hand while the pose is still wrong); HaMeR starts from a
  pretrained ViTPose and never meets this. Measured, a tiny model overfitting 16 crops for
  300 steps: 2D term 1.87 without, 1.01 with weight 0.05 (3.46 before the head's read-outs
  had HaMeR's small init).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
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
    camera: float = 0.0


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


def fit_weak_perspective(joints: Tensor, gt_2d: Tensor, crop_size: int = CROP_SIZE) -> Tensor:
    """The (s, tx, ty) that maps joints (B, K, 3) onto gt_2d (B, K, 3: pixels + confidence)
    best in (confidence-weighted) least squares under the regressor's projection at f =
    FOCAL_LENGTH, where a point lands at (crop_size / 2) s (X + t) + crop_size / 2 up to a
    1 / (1 + Z / tz) term that is under 1% at HaMeR's depths. Returns (B, 3), no gradient."""
    w = gt_2d[..., 2:].detach()
    x, y = joints[..., :2].detach().unbind(-1)
    u, v = (gt_2d[..., :2].detach() - crop_size / 2).unbind(-1)  # = a X + b per axis
    sw = w[..., 0].sum(1).clamp_min(1e-6)

    def mean(t):
        return (w[..., 0] * t).sum(1) / sw

    mx, my, mu, mv = mean(x), mean(y), mean(u), mean(v)
    cov = mean((x - mx[:, None]) * (u - mu[:, None]) + (y - my[:, None]) * (v - mv[:, None]))
    var = mean((x - mx[:, None]) ** 2 + (y - my[:, None]) ** 2).clamp_min(1e-12)
    a = (cov / var).clamp_min(1e-3)  # pixels per metre
    s = a / (crop_size / 2)
    return torch.stack([s, mu / a - mx, mv / a - my], dim=-1)


def camera_loss(cam: Tensor, joints: Tensor, gt_2d: Tensor, gt_3d: Tensor) -> Tensor:
    """|log s - log s*| + the translation error in normalised crop units (0.5 s* |dt|),
    against `fit_weak_perspective` of the ground-truth 3D keypoints (root-relative, placed at
    the predicted root) and 2D keypoints. cam (B, 3), joints (B, K, 3) -> () batch mean."""
    root = joints[:, ROOT : ROOT + 1].detach()
    target = fit_weak_perspective(gt_3d[..., :3] - gt_3d[:, ROOT : ROOT + 1, :3] + root, gt_2d)
    scale = (cam[:, 0].clamp_min(1e-6).log() - target[:, 0].log()).abs()
    shift = 0.5 * target[:, :1] * (cam[:, 1:] - target[:, 1:]).abs()
    return (scale + shift.sum(1)).mean()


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
    if w.camera:
        terms["camera"] = camera_loss(
            out.cam, out.joints, batch["keypoints_2d"], batch["keypoints_3d"]
        )
    terms["loss"] = sum(getattr(w, k) * v for k, v in terms.items())
    return terms
