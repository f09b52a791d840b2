"""The resumable single-process training loop the sampler-driven stages share (warm-up,
keypoints): draw a batch, one optimiser step with gradient clipping, and on their periods
log scalars, evaluate, checkpoint and save the stage's model; stop early at `max_minutes`.

Batches are drawn from `np.random.default_rng([seed, step])`, so a resumed run sees what an
uninterrupted one would. The last step always evaluates, checkpoints and saves.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from tqdm import tqdm

from training.checkpoint import save_checkpoint

log = logging.getLogger(__name__)


class LoopConfig(Protocol):
    """The `TrainConfig` fields the loop reads (each stage's TrainConfig has them)."""

    steps: int
    batch_size: int
    grad_clip: float
    log_every: int
    eval_every: int
    checkpoint_every: int
    keep_checkpoints: int
    max_minutes: float


def train_steps(
    *,
    desc: str,
    tc: LoopConfig,
    seed: int,
    start: int,
    model: torch.nn.Module,
    optimizer,
    scheduler,
    ckpt_dir: Path,
    resolved: dict,
    scalars,
    batch: Callable[[np.random.Generator, int], dict],
    losses: Callable[[dict], dict[str, torch.Tensor]],
    evaluate: Callable[[], dict[str, float]],
    save: Callable[[int, dict[str, float]], None],
    postfix: Callable[[dict[str, float]], dict[str, str]],
    extra_row: Callable[[dict], dict[str, float]] | None = None,
) -> tuple[int, dict[str, float]]:
    """Train from step `start` to `tc.steps` (module docstring).

    Args:
        batch: (rng, batch_size) -> a batch. losses: batch -> named loss terms, "loss" the
            one to minimise. evaluate: () -> held-out metrics. save: (step, metrics) writes
            the stage's model. postfix: a logged row -> the progress bar's postfix.
        extra_row: batch -> more scalars for the logged row.
    Returns:
        (the last step run, or `start` if none; the last held-out metrics, {} if none).
    """
    step, metrics = start, {}
    began = time.monotonic()
    model.train()
    bar = tqdm(range(start, tc.steps), initial=start, total=tc.steps, desc=desc)
    for step in bar:
        t0 = time.perf_counter()
        drawn = batch(np.random.default_rng([seed, step]), tc.batch_size)
        t1 = time.perf_counter()
        terms = losses(drawn)
        optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        grad = torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
        optimizer.step()
        scheduler.step()
        t2 = time.perf_counter()
        done = step + 1
        if done % tc.log_every == 0 or done == tc.steps:
            row = {f"train/{k}": v.item() for k, v in terms.items()}
            row.update(
                {
                    "train/grad_norm": grad.item(),
                    "train/lr": scheduler.get_last_lr()[0],
                    "time/data_s": t1 - t0,
                    "time/step_s": t2 - t1,
                }
            )
            if extra_row is not None:
                row.update(extra_row(drawn))
            scalars.write(done, row)
            bar.set_postfix(**postfix(row))
        if done % tc.eval_every == 0 or done == tc.steps:
            metrics = evaluate()
            scalars.write(done, metrics)
            log.info("step %d: %s", done, metrics)
        out_of_time = tc.max_minutes > 0 and time.monotonic() - began > 60 * tc.max_minutes
        if done % tc.checkpoint_every == 0 or done == tc.steps or out_of_time:
            save_checkpoint(
                ckpt_dir, done, model, optimizer, scheduler, resolved, keep=tc.keep_checkpoints
            )
            save(done, metrics)
        if out_of_time:
            log.warning("max_minutes=%.1f reached at step %d: stopped", tc.max_minutes, done)
            break
    bar.close()
    return step, metrics
