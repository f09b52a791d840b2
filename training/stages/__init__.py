"""Stage registry for `python -m training.run`: stage name -> module path.

A stage module exposes `Config` (a dataclass: its config section, typed) and
`run(cfg: Config, run_dir: Path) -> dict` (metrics of the finished stage). Stages run in the
order a config's `stages` lists them, each in `run_dir/<stage>`; a later stage finds an
earlier one's outputs there (e.g. finetune loads `warmup/completer.pt`). Adding a stage is
one line here.
"""

from __future__ import annotations

import importlib
from types import ModuleType

STAGES: dict[str, str] = {
    "warmup": "training.stages.warmup",
    "base": "training.stages.base",
    "finetune": "training.stages.finetune",
    "evaluate": "training.stages.evaluate",
    "keypoints": "training.stages.keypoints",
}


def get_stage(name: str) -> ModuleType:
    if name not in STAGES:
        raise KeyError(f"unknown stage {name!r}; known: {sorted(STAGES)}")
    return importlib.import_module(STAGES[name])
