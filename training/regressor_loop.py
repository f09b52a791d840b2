"""The optimisation loop shared by the regressor stages (`base`, `finetune`).

Follows the warm-up stage's conventions: AdamW with linear warm-up then cosine decay, a
`tqdm` bar, scalars to TensorBoard and `scalars.jsonl`, resumable checkpoints under
`checkpoints/` with the resolved config next to each, `max_minutes` to stop cleanly.
Batches come from `StepBatchSampler`, a function of the step alone, so a resumed run reads
the same batches an uninterrupted one would. `model` is whatever holds every trainable
module (e.g. regressor + completer), so one checkpoint holds them all; `loss_fn(batch)`
returns a dict with "loss" (and any terms to log).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import DataLoader, IterableDataset
from tqdm import tqdm

from training.checkpoint import resume, save_checkpoint
from training.data.torch_dataset import collate
from training.distributed import DistInfo, StepBatchSampler, all_reduce_mean
from training.stages.warmup import ScalarLog, lr_lambda

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Attributes: steps, batch size (per process), AdamW lr / weight decay, warm-up steps,
    grad clip, torch threads, DataLoader workers, logging / checkpoint periods (steps; the last
    step always checkpoints), checkpoints kept, and a wall-time limit in minutes (0 = none)."""

    steps: int = 1000
    batch_size: int = 8
    lr: float = 1e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 50
    grad_clip: float = 1.0
    threads: int = 2
    num_workers: int = 0
    log_every: int = 10
    checkpoint_every: int = 200
    keep_checkpoints: int = 2
    max_minutes: float = 0.0


def _stream(dataset: IterableDataset, cfg: TrainConfig, info: DistInfo):
    """HaMeR shards: epoch after epoch of the stream (a resumed run restarts the stream, so
    its batches are not the uninterrupted run's; shuffle the shard list for variety)."""
    dataset.rank, dataset.world_size = info.rank, info.world_size
    epoch = 0
    while True:
        dataset.set_epoch(epoch)
        empty = True
        for batch in DataLoader(
            dataset,
            batch_size=cfg.batch_size,
            collate_fn=collate,
            num_workers=cfg.num_workers,
            drop_last=True,
        ):
            empty = False
            yield batch
        if empty:
            raise ValueError(f"the training stream has fewer than {cfg.batch_size} samples")
        epoch += 1


def loader(dataset, cfg: TrainConfig, seed: int, start: int, info: DistInfo):
    """Batches for steps [start, cfg.steps) (see `StepBatchSampler`); endless for streams."""
    if isinstance(dataset, IterableDataset):
        return _stream(dataset, cfg, info)
    sampler = StepBatchSampler(len(dataset), cfg.batch_size, seed, start, cfg.steps, info)
    return DataLoader(
        dataset,
        batch_sampler=sampler,
        collate_fn=collate,
        num_workers=cfg.num_workers,
        persistent_workers=False,
    )


def train(
    model: torch.nn.Module,
    params: list[torch.nn.Parameter],
    loss_fn: Callable[[dict], dict],
    dataset,
    cfg: TrainConfig,
    seed: int,
    run_dir: Path,
    resolved: dict,
    name: str,
    info: DistInfo | None = None,
    param_groups: list[dict] | None = None,
) -> dict[str, float]:
    """Optimise `params` (or `param_groups`, AdamW groups with their own lr) for cfg.steps,
    resuming from run_dir/checkpoints; returns the last logged scalars. Only rank 0 writes."""
    info = info or DistInfo()
    optimizer = torch.optim.AdamW(param_groups or params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(cfg))
    ckpt_dir = run_dir / "checkpoints"
    start = resume(ckpt_dir, model, optimizer, scheduler)
    if start >= cfg.steps:
        log.info("%s: already trained to step %d", name, start)
        return {}
    scalars = ScalarLog(run_dir) if info.is_main else None
    began, step, row = time.monotonic(), start, {}
    bar = tqdm(total=cfg.steps, initial=start, desc=name, disable=not info.is_main)
    t0 = time.perf_counter()
    for step, batch in enumerate(loader(dataset, cfg, seed, start, info), start):
        if step >= cfg.steps:
            break
        batch = {k: v.to(info.device) for k, v in batch.items()}
        t1 = time.perf_counter()
        losses = loss_fn(batch)
        optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        grad = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        optimizer.step()
        scheduler.step()
        t2 = time.perf_counter()
        done = step + 1
        bar.update(1)
        if done % cfg.log_every == 0 or done == cfg.steps:
            row = {
                f"train/{k}": all_reduce_mean(v, info).item()
                for k, v in losses.items()
                if v.dim() == 0
            }
            row.update(
                {
                    "train/grad_norm": grad.item(),
                    "train/lr": scheduler.get_last_lr()[0],
                    "time/data_s": t1 - t0,
                    "time/step_s": t2 - t1,
                }
            )
            if scalars is not None:
                scalars.write(done, row)
            bar.set_postfix(loss=f"{row['train/loss']:.4f}")
        out_of_time = cfg.max_minutes > 0 and time.monotonic() - began > 60 * cfg.max_minutes
        if info.is_main and (done % cfg.checkpoint_every == 0 or done == cfg.steps or out_of_time):
            save_checkpoint(
                ckpt_dir, done, model, optimizer, scheduler, resolved, keep=cfg.keep_checkpoints
            )
        if out_of_time:
            log.warning(
                "%s: max_minutes=%.1f reached at step %d: stopped", name, cfg.max_minutes, done
            )
            break
        t0 = time.perf_counter()
    bar.close()
    if scalars is not None:
        scalars.close()
    return row


def save_regressor(path: Path, regressor, asset: str, step: int, config: dict) -> None:
    """Regressor weights + preset + asset (name or path) + provenance (`load_regressor`)."""
    from training.config import to_dict

    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {
            "model": regressor.state_dict(),
            "preset": to_dict(regressor.preset),
            "asset": asset,
            "step": step,
            "config": config,
        },
        tmp,
    )
    tmp.replace(path)


def load_regressor(path: str | Path):
    """A `Regressor` from `save_regressor`'s file (train mode off)."""
    from training.models.regressor import Regressor, RegressorPreset

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no regressor at {path}: run the stage that writes it first")
    state = torch.load(path, map_location="cpu", weights_only=False)
    model = Regressor(RegressorPreset(**state["preset"]), state["asset"])
    model.load_state_dict(state["model"])
    return model.eval()
