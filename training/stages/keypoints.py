"""`keypoints` stage: train the keypoint regressor on kinematic samples (`training.keypoints`).

Data: `KinematicSampler` batches, a function of (seed, step) alone, so a resumed run sees the
batches an uninterrupted one would; a fixed held-out set (`data.heldout_seed`, noisy, the
evaluation's draw) scored every `eval_every` steps. Loss (HaMeR's terms, on our truth):
L1 of the root-relative 3D keypoints (cm), L1 of the 2D keypoints in crop units (clean truth
against the crop camera's projection), squared error of the 16 rotation matrices and of the
betas. Optimiser AdamW, linear warm-up then cosine decay (the warm-up stage's schedule).
Outputs in the stage dir: `checkpoints/` (resumable, config next to each), `scalars.jsonl`
(+ TensorBoard when installed) and `keypoint_regressor.pt` (weights + config: what
`models/keypoint_regressor.pt` is a copy of).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from handtex.pose_prior import check_neutral
from training.checkpoint import resume, seed_everything
from training.config import to_dict
from training.keypoints.data import CameraConfig, KinematicSampler
from training.keypoints.model import (
    KeypointRegressor,
    KeypointRegressorConfig,
    crop_normalise,
    hand_keypoints,
    project_crop,
    save_keypoint_regressor,
)
from training.keypoints.noise import NoiseConfig
from training.stages.warmup import ScalarLog, lr_lambda
from training.step_loop import train_steps

log = logging.getLogger(__name__)


@dataclass
class DataConfig:
    """The asset, the camera/placement draws, the noise model, the pose prior's neutral
    (`KinematicSampler`'s `pose_neutral`) and the held-out set."""

    asset: str = "anny_right"
    camera: CameraConfig = field(default_factory=CameraConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    pose_neutral: str = "rest"
    heldout_seed: int = 1_000_003
    heldout_count: int = 1000

    def __post_init__(self) -> None:
        check_neutral(self.pose_neutral, "pose_neutral")


@dataclass
class LossConfig:
    keypoints_3d: float = 1.0  # per cm
    keypoints_2d: float = 20.0  # per crop unit (1 = half the crop)
    rotations: float = 1.0
    global_orient: float = 1.0  # extra weight on the root rotation
    betas: float = 0.02


@dataclass
class TrainConfig:
    """Optimisation, threads and periods (steps; the last step always checkpoints)."""

    steps: int = 6000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    grad_clip: float = 1.0
    threads: int = 2
    log_every: int = 50
    eval_every: int = 1000
    checkpoint_every: int = 500
    keep_checkpoints: int = 2
    max_minutes: float = 0.0


@dataclass
class Config:
    """The `keypoints` section of a run config."""

    seed: int = 0
    model: KeypointRegressorConfig = field(default_factory=KeypointRegressorConfig)
    data: DataConfig = field(default_factory=DataConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def losses(model: KeypointRegressor, layer, batch: dict, w: LossConfig) -> dict[str, torch.Tensor]:
    pred = model(batch["keypoints_2d"], batch["world_landmarks"])
    rot = torch.cat([pred.global_orient, pred.hand_pose], 1)
    return prediction_losses(pred, hand_keypoints(layer, rot, pred.betas), batch, w)


def prediction_losses(
    pred, kp: torch.Tensor, batch: dict, w: LossConfig
) -> dict[str, torch.Tensor]:
    """The stage's loss terms for a prediction already made and its hand keypoints `kp`
    (B, 21, 3) (the fine-tune has the full mesh at hand and takes its keypoints from it)."""
    rot = torch.cat([pred.global_orient, pred.hand_pose], 1)
    l3d = (kp - batch["keypoints_3d"]).abs().mean() * 100.0
    target_2d = crop_normalise(batch["keypoints_2d_clean"], pred.crop_center, pred.crop_size)
    l2d = (project_crop(kp, pred.cam) - target_2d).abs().mean()
    gt_rot = torch.cat([batch["global_orient"], batch["hand_pose"]], 1)
    lrot = ((rot - gt_rot) ** 2).sum((-1, -2)).mean()
    lgo = ((rot[:, 0] - gt_rot[:, 0]) ** 2).sum((-1, -2)).mean()
    lbeta = ((pred.betas - batch["betas"]) ** 2).mean()
    loss = (
        w.keypoints_3d * l3d
        + w.keypoints_2d * l2d
        + w.rotations * lrot
        + w.global_orient * lgo
        + w.betas * lbeta
    )
    return {
        "loss": loss,
        "kp3d_cm": l3d,
        "kp2d": l2d,
        "rot": lrot,
        "global_orient": lgo,
        "betas": lbeta,
    }


@torch.no_grad()
def heldout_metrics(model: KeypointRegressor, layer, batch: dict) -> dict[str, float]:
    """PA-MPJPE / MPJPE (root-relative) of the 21 keypoints, mm, on a held-out batch."""
    from handtex.pose_metrics import mpjpe, pa_mpjpe

    model.eval()
    pred = model(batch["keypoints_2d"], batch["world_landmarks"])
    kp = hand_keypoints(layer, torch.cat([pred.global_orient, pred.hand_pose], 1), pred.betas)
    model.train()
    p, g = kp.double().numpy(), batch["keypoints_3d"].double().numpy()
    return {
        "heldout/pa_mpjpe_mm": float(pa_mpjpe(p, g).mean() * 1000),
        "heldout/mpjpe_mm": float(mpjpe(p, g).mean() * 1000),
    }


def run(cfg: Config, run_dir: Path) -> dict[str, float]:
    """Train (or resume) the keypoint regressor; returns the final held-out metrics."""
    run_dir.mkdir(parents=True, exist_ok=True)
    tc = cfg.train
    torch.set_num_threads(tc.threads)
    seed_everything(cfg.seed)
    sampler = KinematicSampler.from_config(cfg.data)
    layer = sampler.layer
    heldout = sampler.batch(np.random.default_rng(cfg.data.heldout_seed), cfg.data.heldout_count)
    model = KeypointRegressor(cfg.model)
    log.info(
        "keypoint regressor: %d parameters (%s)",
        sum(p.numel() for p in model.parameters()),
        cfg.model,
    )
    optimizer = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(tc))
    resolved = {"stage": "keypoints", **to_dict(cfg)}
    ckpt_dir = run_dir / "checkpoints"
    start = resume(ckpt_dir, model, optimizer, scheduler)
    scalars = ScalarLog(run_dir)
    final = run_dir / "keypoint_regressor.pt"
    step, metrics = train_steps(
        desc="keypoints",
        tc=tc,
        seed=cfg.seed,
        start=start,
        model=model,
        optimizer=optimizer,
        scheduler=scheduler,
        ckpt_dir=ckpt_dir,
        resolved=resolved,
        scalars=scalars,
        batch=sampler.batch,
        losses=lambda b: losses(model, layer, b, cfg.loss),
        evaluate=lambda: heldout_metrics(model, layer, heldout),
        save=lambda done, m: save_keypoint_regressor(
            final, model, cfg.data.asset, done, resolved, m
        ),
        postfix=lambda row: {
            "loss": f"{row['train/loss']:.3f}",
            "kp3d": f"{row['train/kp3d_cm']:.3f}",
        },
    )
    scalars.close()
    if start >= tc.steps:
        log.info("already trained to step %d", start)
        metrics = heldout_metrics(model, layer, heldout)
    if not final.exists() or start >= tc.steps:
        save_keypoint_regressor(
            final, model, cfg.data.asset, max(start, step + 1), resolved, metrics
        )
    return metrics
