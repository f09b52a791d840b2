"""`python -m bench NAME [options]`: run one benchmark, which writes JSON under bench/results/.

Benchmarks are modules registered in `BENCHES`; each exposes a module docstring (its help),
`add_arguments(parser)` and `run(args) -> int`, and keeps heavy imports (torch) inside `run`
so that `--help` stays instant. Adding one is one line here.
"""

from __future__ import annotations

import argparse
import importlib
import sys

BENCHES: dict[str, str] = {
    "batch": "bench.batch",
    "finetune": "bench.finetune",
    "fit": "bench.fit",
    "fit-speed": "bench.fit_speed",
    "networks": "bench.networks",
    "overlay": "bench.overlay",
    "raster": "bench.raster",
    "real": "bench.real",
    "recall": "bench.recall",
    "realism": "bench.realism",
    "runtime": "bench.runtime",
    "service": "bench.service",
    "synth": "bench.synth",
    "texture": "bench.texture",
    "texture-real": "bench.texture_real",
}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subcommand per registered benchmark."""
    parser = argparse.ArgumentParser(
        prog="python -m bench",
        description="HandTex benchmarks; each writes bench/results/<name>.json.",
    )
    sub = parser.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for name, module_name in BENCHES.items():
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            # One broken or not-yet-written bench must not take the others' --help down.
            sub.add_parser(name, help=f"(unavailable: {err})")
            continue
        doc = (module.__doc__ or name).strip()
        command = sub.add_parser(
            name,
            help=doc.splitlines()[0],
            description=doc,
            formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        )
        module.add_arguments(command)
        command.set_defaults(run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.error(f"benchmark {args.bench!r} could not be imported")
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
