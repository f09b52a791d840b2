"""Checkpoints: model, optimizer, scheduler, step and RNG states, resumable.

Layout of a stage's run dir: `checkpoints/step_0001234.pt` (the newest `keep` are kept) and
`checkpoints/config.yaml`, the resolved config, rewritten next to every checkpoint.
`load_latest` picks the highest step, so a restarted run continues where it stopped.
Files are written to a temporary name and renamed, so a kill mid-write leaves the previous
checkpoint intact.
"""

from __future__ import annotations

import logging
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from training.config import save_config

log = logging.getLogger(__name__)


def rng_state() -> dict[str, Any]:
    # the legacy global numpy RNG is saved because third-party code may draw from it
    return {"python": random.getstate(), "numpy": np.random.get_state(),  # noqa: NPY002
            "torch": torch.get_rng_state()}  # fmt: skip


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002
    torch.manual_seed(seed)


def save_checkpoint(
    directory: Path, step: int, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
    scheduler: Any, config: dict[str, Any], keep: int = 3, **extra: Any,
) -> Path:  # fmt: skip
    """Write `step_{step}.pt` and `config.yaml` under `directory`; prune old checkpoints."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"step_{step:07d}.pt"
    state = {
        "step": step, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "rng": rng_state(), "config": config, **extra,
    }  # fmt: skip
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)
    save_config(config, directory / "config.yaml")
    for old in sorted(directory.glob("step_*.pt"))[:-keep]:
        old.unlink()
    log.info("saved checkpoint %s", path)
    return path


def latest_checkpoint(directory: Path) -> Path | None:
    files = sorted(directory.glob("step_*.pt"))
    return files[-1] if files else None


def load_latest(directory: Path) -> dict[str, Any] | None:
    """The newest checkpoint's state dict (CPU tensors), or None when there is none."""
    path = latest_checkpoint(directory)
    if path is None:
        return None
    log.info("resuming from %s", path)
    return torch.load(path, map_location="cpu", weights_only=False)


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
