"""`python -m training.synth`: generate synthetic hand shards, or preview samples.

  python -m training.synth --out DIR --count N --seed S [--workers W] [--preset NAME]
  python -m training.synth preview --out FILE.png [--count 12] [--seed S] [--preset NAME]

Samples are deterministic in (seed, index): the same command writes the same
bytes whatever the worker count.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

log = logging.getLogger("training.synth")


def generate(args: argparse.Namespace) -> None:
    from training.synth.generate import write_shards

    write_shards(
        args.out, args.seed, args.count, args.workers, args.per_shard, args.backgrounds, args.preset
    )


def preview(args: argparse.Namespace) -> None:
    from training.synth.contact_sheet import contact_sheet
    from training.synth.generate import iter_samples

    samples = list(
        iter_samples(
            args.seed, args.count, 1, args.backgrounds, desc="preview", preset_name=args.preset
        )
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet(samples, columns=args.columns).save(args.out)
    vis = sum(int(s.keypoint_visible.sum()) for s in samples) / (21 * len(samples))
    log.info("wrote %s (%d samples, %.0f%% keypoints visible)", args.out, len(samples), 100 * vis)


def build_parser(preview_mode: bool) -> argparse.ArgumentParser:
    if preview_mode:
        p = argparse.ArgumentParser(
            prog="python -m training.synth preview",
            description="Contact sheet of synthetic samples: crops with keypoints "
            "(green visible, red occluded) above their ground-truth UV textures.",
        )
        p.add_argument("--out", type=Path, required=True, help="PNG to write")
        p.add_argument("--count", type=int, default=12, help="samples to show")
        p.add_argument("--columns", type=int, default=6, help="samples per row")
    else:
        p = argparse.ArgumentParser(
            prog="python -m training.synth",
            description=__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.add_argument("--out", type=Path, required=True, help="folder for the shards")
        p.add_argument("--count", type=int, required=True, help="number of samples")
        p.add_argument("--workers", type=int, default=1, help="generator processes")
        p.add_argument("--per-shard", type=int, default=1000, help="samples per shard file")
    p.add_argument("--seed", type=int, default=0, help="dataset seed")
    p.add_argument("--backgrounds", default=None, help="optional folder of background photos")
    p.add_argument(
        "--preset",
        default=None,
        help="engine preset (training.synth.presets: 'baseline' is the engine before "
        "the realism steps, '+views' ... its steps, '+held_objects' the default with "
        "a held object in a quarter of the hands); default: the engine's defaults, "
        "the realistic renders",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    preview_mode = bool(argv) and argv[0] == "preview"
    args = build_parser(preview_mode).parse_args(argv[1:] if preview_mode else argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.count < 1:
        raise SystemExit("--count must be at least 1")
    (preview if preview_mode else generate)(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
