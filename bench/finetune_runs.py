"""What the two fine-tuning benchmarks share (`bench.finetune` for the image regressor,
`bench.finetune_keypoints` for the keypoint regressor): the completer they start from, the
file names of their variants and the step times their runs logged."""

from __future__ import annotations

import json
from pathlib import Path

COMPLETERS = ["models/texture_prior.pt", "runs/warmup_cpu/warmup/completer.pt"]


def slug(name: str) -> str:
    """A variant's name ("H&M*") as a file-name part ("HMMstar")."""
    return name.replace("&", "M").replace("*", "star").replace("=", "").replace(",", "_")


def pick_completer(arg: str) -> Path:
    """`arg`, else the first of `COMPLETERS` that exists."""
    for c in [arg] if arg else COMPLETERS:
        if Path(c).exists():
            return Path(c)
    raise FileNotFoundError(f"no completer: pass --completer (looked for {arg or COMPLETERS})")


def step_times(run_dir: Path) -> list[float]:
    """Seconds per training step, as `run_dir/scalars.jsonl` logged them."""
    rows = [json.loads(x) for x in (run_dir / "scalars.jsonl").read_text().splitlines()]
    return [r["time/step_s"] for r in rows if "time/step_s" in r]
