"""`base` stage: train BaseNet (the regressor) with HaMeR's losses (`training.losses`).

Data: `training.data.torch_dataset` (synthetic by default, our shards or HaMeR's when
configured), augmented as HaMeR does (`training.augment`). Optional initialisation from a
HaMeR-format checkpoint (`model.hamer_checkpoint`) or one of our regressor files.
Multi-GPU via torchrun (`training.distributed`). Outputs in the stage dir: `checkpoints/`,
`tb/`, `scalars.jsonl` and `regressor.pt` (final weights: what `finetune` starts from).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch

from training.checkpoint import seed_everything
from training.config import to_dict
from training.data.torch_dataset import DataConfig
from training.distributed import barrier, init, unwrap, wrap
from training.losses import LossWeights, base_loss
from training.regressor_loop import TrainConfig, load_regressor, save_regressor, train

log = logging.getLogger(__name__)


@dataclass
class ModelConfig:
    """Attributes: regressor preset, hand asset (name or .npz path), and optional initial
    weights: `hamer_checkpoint` (a HaMeR Lightning .ckpt; needs a MANO asset) or `init` (one of
    our regressor.pt files); "" = random init."""

    preset: str = "default"
    asset: str = "anny_right"
    hamer_checkpoint: str = ""
    init: str = ""


@dataclass
class Config:
    """The `base` section of a run config."""

    seed: int = 0
    device: str = "auto"
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    loss: LossWeights = field(default_factory=LossWeights)
    train: TrainConfig = field(default_factory=lambda: TrainConfig(lr=3e-4))


def build_regressor(cfg: ModelConfig):
    """The configured regressor, initialised as `cfg` says."""
    from training.models.regressor import Regressor

    if cfg.init:
        return load_regressor(cfg.init)
    if cfg.hamer_checkpoint:
        from training.models.hamer_checkpoint import load_hamer_checkpoint

        model, report = load_hamer_checkpoint(cfg.hamer_checkpoint, cfg.asset, cfg.preset)
        log.info("HaMeR checkpoint %s: %s", cfg.hamer_checkpoint, report)
        return model
    return Regressor(cfg.preset, cfg.asset)


def run(cfg: Config, run_dir: Path) -> dict[str, float]:
    """Train (or resume) BaseNet; writes run_dir/regressor.pt and returns the last scalars."""
    from training.data.torch_dataset import build_dataset

    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.train.threads)
    seed_everything(cfg.seed)
    info = init(cfg.device)
    regressor = build_regressor(cfg.model).to(info.device).train()
    log.info("regressor %s: %s parameters", cfg.model.preset, regressor.num_parameters())
    model = wrap(regressor, info)
    dataset = build_dataset(cfg.data, cfg.seed)
    resolved = {"stage": "base", **to_dict(cfg)}

    def loss_fn(batch: dict) -> dict:
        return base_loss(model(batch["image"]), batch, cfg.loss)

    params = [p for p in regressor.parameters() if p.requires_grad]
    metrics = train(
        regressor, params, loss_fn, dataset, cfg.train, cfg.seed, run_dir, resolved, "base", info
    )
    if info.is_main:
        save_regressor(
            run_dir / "regressor.pt", unwrap(regressor), cfg.model.asset, cfg.train.steps, resolved
        )
    barrier(info)  # later stages (on every rank) read what rank 0 wrote
    return metrics
