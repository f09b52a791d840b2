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

Before the first step the whole config is checked (`training.check`): every stage section
parsed (unknown keys and wrong types refused with their dotted path), the stages' inputs
chained, every file and glob there, the devices there, one batch of each stage's data
loaded. `--check` runs only that, one line per check, and exits 1 at the first group that
fails, saying what is missing and what produces it:

    python -m training.run --config configs/a100.yaml --check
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

import yaml

from training.check import ConfigCheckError, check_config, parse_stage
from training.config import apply_overrides, load_config, save_config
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
    parser.add_argument(
        "--check",
        action="store_true",
        help="check the config and exit, training nothing: schema, stage chain, files, "
        "devices, one batch of data (exit 1 at the first group that fails); a run does the "
        "same checks before its first step",
    )
    parser.add_argument("--log-level", default="INFO")
    return parser


CHECK_FORMAT = "%(message)s"
RUN_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def setup_console(level: str, fmt: str = RUN_FORMAT) -> None:
    """Log to stderr (once per process: `main` may be called again, as tests do)."""
    root = logging.getLogger()
    root.setLevel(level)
    for handler in root.handlers:
        if handler.get_name() == "training.run:console":
            handler.setFormatter(logging.Formatter(fmt))
            return
    handler = logging.StreamHandler(sys.stderr)
    handler.set_name("training.run:console")
    handler.setFormatter(logging.Formatter(fmt))
    root.addHandler(handler)


def setup_logging(run_dir: Path, level: str) -> None:
    """The console and `run_dir/run.log`."""
    setup_console(level)
    run_dir.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(run_dir / "run.log")
    handler.setFormatter(logging.Formatter(RUN_FORMAT))
    logging.getLogger().addHandler(handler)


def run(config: dict) -> dict[str, dict]:
    """Run every stage of a resolved config dict; returns {stage: metrics}. It does not check
    the config first (`main` does: `training.check.check_config`)."""
    run_dir = Path(config["run_dir"])
    save_config(config, run_dir / "config.yaml")
    results = {}
    for name in config.get("stages", []):
        cfg = parse_stage(config, name)
        log.info("stage %s in %s", name, run_dir / name)
        results[name] = get_stage(name).run(cfg, run_dir / name)
    return results


def _message(err: BaseException) -> str:
    return str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_console(args.log_level, CHECK_FORMAT if args.check else RUN_FORMAT)
    try:
        config = apply_overrides(load_config(args.config), args.overrides)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        log.error("%s: %s", args.config, _message(err))
        return 1
    try:
        checks = check_config(config)
    except ConfigCheckError as err:
        log.error(
            "%s: %d %s check(s) failed (listed above); %s",
            args.config,
            len(err.failed),
            err.group,
            "fix them and check again" if args.check else "not starting",
        )
        return 1
    log.info("%s: all %d checks passed", args.config, len(checks))
    if args.check:
        return 0
    setup_logging(Path(config["run_dir"]), args.log_level)
    results = run(config)
    log.info("done: %s", json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
