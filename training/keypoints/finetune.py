"""Texture-guided fine-tuning (paper sec. 3.3) of the keypoint regressor, on rendered hands.

The paper fine-tunes HaMeR's head with its image backbone frozen. Here the frozen backbone is
the landmark network (its readings of each render are computed once, `renders`), and the
regressor (an MLP on those readings) is the head: all of it trains. Per step, on a batch of
renders: L_base = the `keypoints` stage's terms (`prediction_losses`) against the render's
truth, plus, except for the control, lambda_tex * L_tex: the predicted mesh placed by the
regressor's crop camera (`crop_camera`) on the render it read, textured by the completer from
the pixels that mesh back-projects, compared with the render (`training.photometric`).
Variants, completer choice and the camera-detach rule are the image fine-tune's
(`training.stages.finetune`); batches are drawn from (seed, step) (`training.step_loop`), so
a resumed run sees the same batches and every variant of a seed sees the same ones.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from handtex.camera import CROP_SIZE, FOCAL_LENGTH
from training.keypoints.model import KeypointPrediction, crop_to_image, project_crop
from training.keypoints.renders import RendersConfig
from training.stages.keypoints import LossConfig, TrainConfig

log = logging.getLogger(__name__)


def _default_train() -> TrainConfig:
    return TrainConfig(
        steps=300,
        batch_size=8,
        lr=1e-4,
        warmup_steps=20,
        threads=1,
        log_every=10,
        eval_every=100,
        checkpoint_every=100,
    )


@dataclass
class KeypointFinetuneConfig:
    """`finetune.keypoints` (used when `finetune.regressor` is "keypoints"): the regressor to
    start from, the renders (training and held-out), the L_base weights and the step loop."""

    init: str = "models/keypoint_regressor.pt"
    renders: RendersConfig = field(default_factory=RendersConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=_default_train)


def crop_camera(pred: KeypointPrediction) -> tuple[torch.Tensor, torch.Tensor]:
    """The regressor's camera as a pinhole on the image it read: translation (B, 3) of the
    hand frame and intrinsics (B, 3, 3) in that image's pixels.

    Its weak-perspective cam (s, tx, ty) lives in a virtual 256-pixel crop (`crop_center`,
    `crop_size`): a point projects to crop_center + f (x / z) crop_size / 256 with
    z = z + 2 f / (256 s); that is a pinhole with focal f crop_size / 256 and principal point
    crop_center (the same map as `project_crop` then `crop_to_image`, tested)."""
    s, txy = pred.cam[:, :1], pred.cam[:, 1:]
    tz = 2.0 * FOCAL_LENGTH / (CROP_SIZE * s)
    translation = torch.cat([txy, tz], 1)
    focal = FOCAL_LENGTH * pred.crop_size / CROP_SIZE
    k = torch.zeros(len(focal), 3, 3, dtype=pred.cam.dtype, device=pred.cam.device)
    k[:, 0, 0], k[:, 1, 1] = focal, focal
    k[:, :2, 2], k[:, 2, 2] = pred.crop_center, 1.0
    return translation, k


def best_crop_camera(points: torch.Tensor, target: torch.Tensor, iters: int = 1000) -> torch.Tensor:
    """(B, 3) the crop camera (s, tx, ty) that best projects hand-frame `points` (B, N, 3)
    onto `target` (B, N, 2) crop units (L1, Adam): how well the regressor's camera model can
    place even the true mesh on a render."""
    s = torch.full((len(points), 1), 5.5, requires_grad=True)
    t = torch.zeros(len(points), 2, requires_grad=True)
    opt = torch.optim.Adam([s, t], lr=0.05)
    with torch.enable_grad():  # callers evaluate under no_grad
        for _ in range(iters):
            opt.zero_grad()
            loss = (project_crop(points, torch.cat([s, t], 1)) - target).abs().mean()
            loss.backward()
            opt.step()
    return torch.cat([s, t], 1).detach()


class TruthRegressor(torch.nn.Module):
    """Answers the renders it was made from with their truth: pose and shape, and the best
    crop camera for them (`best_crop_camera`); scored like a regressor, it is the ceiling the
    regressor's camera model leaves in 2D (3D errors zero)."""

    def __init__(self, renders) -> None:
        super().__init__()
        from training.keypoints.model import crop_normalise, keypoint_crop

        self.truth = renders.batch(np.arange(len(renders)))
        centre, size = keypoint_crop(self.truth["keypoints_2d_clean"])
        target = crop_normalise(self.truth["keypoints_2d_clean"], centre, size)
        self.cam = best_crop_camera(self.truth["keypoints_3d"], target)
        self.centre, self.size, self.served = centre, size, 0

    def prediction(self, idx) -> KeypointPrediction:
        """The truth of renders `idx` (a slice or index array) as a prediction."""
        t = self.truth
        return KeypointPrediction(
            t["global_orient"][idx],
            t["hand_pose"][idx],
            t["betas"][idx],
            self.cam[idx],
            self.centre[idx],
            self.size[idx],
        )

    def forward(
        self, keypoints_2d: torch.Tensor, world_landmarks: torch.Tensor
    ) -> KeypointPrediction:
        # called in order over the set by `predict_rows`: serve the next rows
        idx = slice(self.served, self.served + len(keypoints_2d))
        self.served = (self.served + len(keypoints_2d)) % len(self.cam)
        return self.prediction(idx)


def forward(model, layer, batch: dict):
    """(prediction, the hand layer's output for it) for a batch of `RenderedSet.batch`."""
    pred = model(batch["keypoints_2d"], batch["world_landmarks"])
    return pred, layer(pred.global_orient, pred.hand_pose, pred.betas)


@torch.no_grad()
def predict_rows(model, layer, renders, batch_size: int = 64) -> dict[str, list[np.ndarray]]:
    """The regressor over every render, in `training.stages.evaluate.pose_metrics`'s row
    format: its mesh keypoints projected by its crop camera onto the render (pixels) against
    the truth with visibility, and its 3D keypoints and vertices (Procrustes-aligned there)."""
    model.eval()
    rows: dict[str, list] = {
        k: [] for k in ("kp2d", "gt2d", "visible", "joints", "gt3d", "verts", "gt_verts")
    }
    ones = np.ones((21, 1), np.float32)
    for start in range(0, len(renders), batch_size):
        idx = np.arange(start, min(len(renders), start + batch_size))
        pred, out = forward(model, layer, renders.batch(idx))
        kp2d = crop_to_image(
            project_crop(out.keypoints, pred.cam), pred.crop_center, pred.crop_size
        )
        for j, i in enumerate(idx):
            rows["kp2d"].append(kp2d[j].numpy())
            rows["gt2d"].append(np.concatenate([renders.keypoints_2d[i], ones], 1))
            rows["visible"].append(renders.visible[i])
            rows["joints"].append(out.keypoints[j].numpy())
            rows["gt3d"].append(np.concatenate([renders.keypoints_3d[i], ones], 1))
            rows["verts"].append(out.vertices[j].numpy())
            rows["gt_verts"].append(renders.vertices[i])
    return rows


def landmark_rows(renders) -> dict[str, list[np.ndarray]]:
    """The landmark network's own keypoints on the renders, as 2D rows (its reference)."""
    ones = np.ones((21, 1), np.float32)
    nan3 = np.zeros((21, 4), np.float32)  # no 3D in the row: pose_metrics reports NaN
    return {
        "kp2d": list(renders.lm_keypoints),
        "gt2d": [np.concatenate([k, ones], 1) for k in renders.keypoints_2d],
        "visible": list(renders.visible),
        "joints": [np.zeros((21, 3))] * len(renders),
        "gt3d": [nan3] * len(renders),
        "verts": [None] * len(renders),
        "gt_verts": [None] * len(renders),
    }


def quick_metrics(model, layer, renders) -> dict[str, float]:
    """The held-out figures logged during training: occluded / all PCK@0.10, PA-MPJPE."""
    from training.stages.evaluate import pose_metrics

    rows = {r["subset"]: r for r in pose_metrics(predict_rows(model, layer, renders))}
    model.train()
    return {
        "heldout/pck@0.10_all": rows["all"]["pck@0.10"],
        "heldout/pck@0.10_occluded": rows["occluded"]["pck@0.10"],
        "heldout/pa_mpjpe_mm": rows["all"]["pa_mpjpe_mm"],
    }


def run(cfg, run_dir: Path) -> dict[str, float]:
    """Fine-tune (or resume) the keypoint regressor for `cfg` (a `finetune.Config` whose
    `regressor` is "keypoints"); writes run_dir/keypoint_regressor.pt (+ completer.pt for the
    variants that train it)."""
    from handtex.assets import load_asset
    from training.checkpoint import resume, seed_everything
    from training.config import to_dict
    from training.hand import HandLayer
    from training.keypoints.model import load_keypoint_regressor, save_keypoint_regressor
    from training.keypoints.renders import load_renders
    from training.photometric import MeshTopology, predicted_camera_vertices
    from training.stages.keypoints import prediction_losses
    from training.stages.warmup import ScalarLog, lr_lambda, save_completer
    from training.step_loop import train_steps
    from training.texture_finetune import FinetuneModel, add_texture_term, build_completer

    kc, tc, tex = cfg.keypoints, cfg.keypoints.train, cfg.texture
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(tc.threads)
    seed_everything(cfg.seed)
    regressor, state = load_keypoint_regressor(kc.init)
    asset = load_asset(state["asset"])
    layer = HandLayer(asset)
    train_set, heldout = load_renders(kc.renders)
    completer = build_completer(cfg, run_dir)
    trains_completer = cfg.variant in ("H&M", "H&M*")
    model = FinetuneModel(regressor, completer, trains_completer).train()
    lambda_tex = 0.0 if cfg.variant == "control" else tex.lambda_tex
    mesh = MeshTopology(asset)
    groups = [{"params": list(regressor.parameters())}]
    if trains_completer:
        groups.append({"params": list(completer.parameters()), "lr": tex.completer_lr})
    optimizer = torch.optim.AdamW(groups, lr=tc.lr, weight_decay=tc.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(tc))
    resolved = {"stage": "finetune", **to_dict(cfg)}
    ckpt_dir = run_dir / "checkpoints"
    start = resume(ckpt_dir, model, optimizer, scheduler)
    log.info(
        "finetune[keypoints %s]: %d training renders, lambda_tex=%g, from step %d",
        cfg.variant,
        len(train_set),
        lambda_tex,
        start,
    )

    def losses(batch: dict) -> dict[str, torch.Tensor]:
        pred, out = forward(regressor, layer, batch)
        terms = prediction_losses(pred, out.keypoints, batch, kc.loss)
        if lambda_tex > 0:
            translation, k = crop_camera(pred)
            vertices = out.vertices
            if not tex.shape_grad:  # the same mesh, its shape a constant for L_tex
                vertices = layer(pred.global_orient, pred.hand_pose, pred.betas.detach()).vertices
            verts = predicted_camera_vertices(
                SimpleNamespace(vertices=vertices, cam_t=translation), tex.camera_grad
            )
            add_texture_term(terms, batch["image"], verts, k, completer, mesh, tex, lambda_tex)
        return terms

    def save(done: int, metrics: dict) -> None:
        save_keypoint_regressor(
            run_dir / "keypoint_regressor.pt", regressor, state["asset"], done, resolved, metrics
        )
        if trains_completer:
            save_completer(run_dir / "completer.pt", completer, done, resolved)

    scalars = ScalarLog(run_dir)
    _, metrics = train_steps(
        desc=f"finetune[keypoints {cfg.variant}]",
        tc=tc,
        seed=cfg.seed,
        start=start,
        model=model,
        optimizer=optimizer,
        scheduler=scheduler,
        ckpt_dir=ckpt_dir,
        resolved=resolved,
        scalars=scalars,
        batch=lambda rng, size: train_set.batch(rng.integers(len(train_set), size=size)),
        losses=losses,
        evaluate=lambda: quick_metrics(regressor, layer, heldout),
        save=save,
        postfix=lambda row: {
            "loss": f"{row['train/loss']:.3f}",
            "tex": f"{row.get('train/tex', 0.0):.3f}",
        },
    )
    scalars.close()
    if start >= tc.steps:
        log.info("already trained to step %d", start)
        metrics = quick_metrics(regressor, layer, heldout)
    return metrics
