"""`python -m training.run --config FILE [key=value ...]`: run the stages a config lists.

A config (YAML or JSON) has top-level `run_dir`, `seed` and `stages` (a list of names from
`training.stages.STAGES`), and one section per stage named after it, e.g.

    run_dir: runs/warmup_cpu
    seed: 0
    stages: [warmup]
    warmup: {train: {steps: 4000}}

Overrides are dotted keys (`warmup.train.steps=100 run_dir=runs/x`), typed (see
`training.config`). Each stage runs in `run_dir/<stage>`, fixed-seeded with the top-level
`seed` unless its section sets one, saves its resolved config next to every checkpoint, and
resumes from its last checkpoint when the command is run again. Logs go to the console and
to `run_dir/run.log`.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

# Before torch loads OpenMP: on a shared, oversubscribed CPU, spinning OpenMP workers wait
# for descheduled peers at every barrier (we measured 7-16 s instead of 0.6 s per step at
# load 7 on 2 cores); passive waiting yields the core instead.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from training.config import apply_overrides, from_dict, load_config, save_config
from training.stages import STAGES, get_stage

log = logging.getLogger("training.run")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m training.run",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="YAML/JSON run config")
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="key=value",
        help=f"dotted overrides; stages: {', '.join(STAGES)}",
    )
    parser.add_argument("--log-level", default="INFO")
    return parser


def setup_logging(run_dir: Path, level: str) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    root = logging.getLogger()
    root.setLevel(level)
    for handler in (logging.StreamHandler(sys.stderr), logging.FileHandler(run_dir / "run.log")):
        handler.setFormatter(fmt)
        root.addHandler(handler)


def run(config: dict) -> dict[str, dict]:
    """Run every stage of a resolved config dict; returns {stage: metrics}."""
    run_dir = Path(config["run_dir"])
    save_config(config, run_dir / "config.yaml")
    results = {}
    for name in config.get("stages", []):
        stage = get_stage(name)
        section = dict(config.get(name) or {})
        section.setdefault("seed", config.get("seed", 0))
        cfg = from_dict(stage.Config, section, name)
        log.info("stage %s in %s", name, run_dir / name)
        results[name] = stage.run(cfg, run_dir / name)
    return results


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    config = apply_overrides(load_config(args.config), args.overrides)
    setup_logging(Path(config["run_dir"]), args.log_level)
    results = run(config)
    log.info("done: %s", json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
