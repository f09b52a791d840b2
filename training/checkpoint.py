"""Checkpoints: model, optimizer, scheduler, step and RNG states, resumable.

Layout of a stage's run dir: `checkpoints/step_0001234.pt` (the newest `keep` are kept) and
`checkpoints/config.yaml`, the resolved config, rewritten next to every checkpoint.
`load_latest` picks the highest readable step, so a restarted run continues where it stopped.
Files are written to a temporary name, flushed to the disk (fsync) and renamed, and the
rename is flushed too: a kill mid-write leaves the previous checkpoint intact, and a save that
returned survives a power loss. A checkpoint that still cannot be read (a full disk, a file
copied half-way) is logged with the reason, set aside as `step_*.pt.unreadable`, and the run
resumes from the newest one that can.
"""

from __future__ import annotations

import logging
import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from training.config import save_config

log = logging.getLogger(__name__)


def rng_state() -> dict[str, Any]:
    # the legacy global numpy RNG is saved because third-party code may draw from it
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002
    torch.manual_seed(seed)


def save_checkpoint(
    directory: Path,
    step: int,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: Any,
    config: dict[str, Any],
    keep: int = 3,
    **extra: Any,
) -> Path:
    """Write `step_{step}.pt` and `config.yaml` under `directory`; prune old checkpoints."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"step_{step:07d}.pt"
    state = {
        "step": step,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "rng": rng_state(),
        "config": config,
        **extra,
    }
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)
    fsync_directory(directory)
    save_config(config, directory / "config.yaml")
    for old in sorted(directory.glob("step_*.pt"))[:-keep]:
        old.unlink()
    log.info("saved checkpoint %s", path)
    return path


def fsync_directory(directory: Path) -> None:
    """Flush a folder's entries (a rename into it) to the disk; a no-op where the OS cannot."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # Windows cannot open a folder
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


UNREADABLE_SUFFIX = ".unreadable"


def load_latest(directory: Path) -> dict[str, Any] | None:
    """The newest readable checkpoint's state dict (CPU tensors), or None when there is none.

    An unreadable newer one is logged with the reason and renamed to `*.pt.unreadable`, out of
    the `step_*.pt` glob: kept for a post-mortem, never again taken as the newest, nor pruned
    in place of a good one.
    """
    for path in sorted(directory.glob("step_*.pt"), reverse=True):
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
            step = int(state["step"])
        except Exception as err:  # any failure to read it makes it unusable
            aside = path.with_name(path.name + UNREADABLE_SUFFIX)
            log.warning(
                "skipping unreadable checkpoint %s (%d bytes): %s: %s; renamed to %s",
                path,
                path.stat().st_size,
                type(err).__name__,
                str(err).strip().splitlines()[0] if str(err).strip() else "no message",
                aside.name,
            )
            path.replace(aside)
            continue
        log.info("resuming from %s (step %d)", path, step)
        return state
    return None


def resume(directory: Path, model, optimizer, scheduler) -> int:
    """Restore model, optimizer, scheduler and RNG states from the latest checkpoint.

    Returns the step to continue from (0 when `directory` holds no checkpoint).
    """
    state = load_latest(directory)
    if state is None:
        return 0
    model.load_state_dict(state["model"])
    optimizer.load_state_dict(state["optimizer"])
    scheduler.load_state_dict(state["scheduler"])
    set_rng_state(state["rng"])
    return int(state["step"])
