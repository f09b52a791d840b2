"""`finetune` stage (paper sec. 3.3): backbone frozen, head trained with L_base + lambda_tex L_tex.

Variants (`variant`), as in the paper's ablation:
- `H`: the warmed-up completer, frozen (the paper's best);
- `H&M`: the warmed-up completer, trained along with the head (`completer_lr`);
- `H&M*`: a completer of the same architecture from scratch, trained along;
- `control`: the same steps, data and schedule with lambda_tex = 0 (no texture path), so a
  gain of `H` can be told apart from the extra training.
Starts from `init` ("base": the `base` stage's `regressor.pt` next to this stage dir, or a
path) and `completer` ("warmup": `../warmup/completer.pt`, or a path such as
`models/texture_prior.pt`; not the residual `texture_completer.pt`, which copies its samples,
so that its L_tex barely depends on where the mesh is: MODEL_CARD.md). L_tex is
`training.photometric.texture_loss` on the predicted mesh in the crop camera. Outputs:
`checkpoints/`, `tb/`, `scalars.jsonl`, `regressor.pt` and, for the variants that train it,
`completer.pt`.

`regressor: keypoints` fine-tunes the keypoint regressor instead (the landmark network as the
frozen backbone, on renders it has read; `training.keypoints.finetune`, section `keypoints`),
with the same variants, completer and texture settings; it writes `keypoint_regressor.pt`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch

from handtex.assets import load_asset
from training.checkpoint import seed_everything
from training.config import to_dict
from training.data.torch_dataset import DataConfig
from training.distributed import barrier, init, wrap
from training.keypoints.finetune import KeypointFinetuneConfig
from training.losses import LossWeights, base_loss
from training.photometric import (
    MeshTopology,
    crop_intrinsics,
    predicted_camera_vertices,
)
from training.regressor_loop import TrainConfig, load_regressor, save_regressor, train
from training.texture.completer import CompleterConfig
from training.texture_finetune import (
    FinetuneModel,
    add_texture_term,
    build_completer,
    resolve_input,
)

log = logging.getLogger(__name__)

VARIANTS = ("H", "H&M", "H&M*", "control")
REGRESSORS = ("image", "keypoints")


@dataclass
class TextureConfig:
    """The texture path: lambda_tex, the completer's input cap (`subsample`), the erosion of
    back-projected pixels from the silhouette, antialiased edges, the completer's lr when
    it is trained (H&M, H&M*), and whether L_tex may move the camera (`camera_grad`; off by
    default: see `training.photometric.predicted_camera_vertices` for the collapse it allows)
    and the shape (`shape_grad`, keypoint regressor only: with the camera detached, L_tex
    still shrinks the hand through the betas while L_base's 2D term moves the camera closer
    to keep the keypoints; measured in bench/results/finetune_keypoints.md)."""

    lambda_tex: float = 0.1
    max_samples: int = 2000
    erode: int = 1
    soft_edges: bool = True
    completer_lr: float = 1e-4
    camera_grad: bool = False
    shape_grad: bool = True


@dataclass
class Config:
    """The `finetune` section of a run config. `regressor`: "image" (HaMeR's architecture:
    `init`, `data`, `loss`, `train`) or "keypoints" (the `keypoints` section)."""

    seed: int = 0
    device: str = "auto"
    regressor: str = "image"
    variant: str = "H"
    init: str = "base"
    completer: str = "warmup"
    completer_model: CompleterConfig = field(default_factory=CompleterConfig)
    texture: TextureConfig = field(default_factory=TextureConfig)
    data: DataConfig = field(default_factory=DataConfig)
    loss: LossWeights = field(default_factory=LossWeights)
    train: TrainConfig = field(default_factory=lambda: TrainConfig(lr=1e-4))
    keypoints: KeypointFinetuneConfig = field(default_factory=KeypointFinetuneConfig)


def validate(cfg: Config) -> None:
    """Raise ValueError naming the key when a value is outside what the stage implements
    (`run` calls it; so does `training.check`, before anything trains)."""
    if cfg.variant not in VARIANTS:
        raise ValueError(f"finetune.variant must be one of {VARIANTS}, got {cfg.variant!r}")
    if cfg.regressor not in REGRESSORS:
        raise ValueError(f"finetune.regressor must be one of {REGRESSORS}, got {cfg.regressor!r}")
    if cfg.regressor == "image" and not cfg.texture.shape_grad:
        raise ValueError(
            "finetune.texture.shape_grad=false is implemented for the keypoint "
            "regressor only (regressor: keypoints)"
        )


def run(cfg: Config, run_dir: Path) -> dict[str, float]:
    """Fine-tune (or resume) the head; writes run_dir/regressor.pt."""
    from training.data.torch_dataset import build_dataset

    validate(cfg)
    if cfg.regressor == "keypoints":
        from training.keypoints import finetune as keypoint_finetune

        return keypoint_finetune.run(cfg, run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.train.threads)
    seed_everything(cfg.seed)
    info = init(cfg.device)
    base_path = resolve_input(cfg.init, run_dir, "base", "regressor.pt")
    base_state = torch.load(base_path, map_location="cpu", weights_only=False)
    regressor = load_regressor(base_path)
    completer = build_completer(cfg, run_dir)
    trains_completer = cfg.variant in ("H&M", "H&M*")
    model = FinetuneModel(regressor, completer, trains_completer).to(info.device).train()
    lambda_tex = 0.0 if cfg.variant == "control" else cfg.texture.lambda_tex
    mesh = MeshTopology(load_asset(base_state["asset"])).to(info.device)
    k = crop_intrinsics(256, info.device)
    forward = wrap(regressor, info)
    tc = cfg.texture
    dataset = build_dataset(cfg.data, cfg.seed)
    resolved = {"stage": "finetune", **to_dict(cfg)}

    def loss_fn(batch: dict) -> dict:
        out = forward(batch["image"])
        losses = base_loss(out, batch, cfg.loss)
        if lambda_tex > 0:
            verts = predicted_camera_vertices(out, tc.camera_grad)
            add_texture_term(losses, batch["image"], verts, k, completer, mesh, tc, lambda_tex)
        return losses

    head = [p for p in regressor.parameters() if p.requires_grad]
    groups = [{"params": head}]
    if trains_completer:
        groups.append({"params": list(completer.parameters()), "lr": tc.completer_lr})
    params = [p for g in groups for p in g["params"]]
    log.info(
        "finetune %s: %d trainable parameters, lambda_tex=%g",
        cfg.variant,
        sum(p.numel() for p in params),
        lambda_tex,
    )
    metrics = train(
        model,
        params,
        loss_fn,
        dataset,
        cfg.train,
        cfg.seed,
        run_dir,
        resolved,
        f"finetune[{cfg.variant}]",
        info,
        param_groups=groups,
    )
    if info.is_main:
        save_regressor(
            run_dir / "regressor.pt", regressor, base_state["asset"], cfg.train.steps, resolved
        )
        if trains_completer:
            from training.stages.warmup import save_completer

            save_completer(run_dir / "completer.pt", completer, cfg.train.steps, resolved)
    barrier(info)  # later stages (on every rank) read what rank 0 wrote
    return metrics
