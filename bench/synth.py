"""Synthetic data engine speed and statistics: samples per second, occlusion, skin tones.

Generates `--count` samples of `SyntheticHands` (seed 0) with one process and with
`--workers` processes, and writes samples/s, the keypoint visibility rate in the default
settings, and the spread of the drawn skin tones (tone scale and mean texture luminance)
to bench/results/synth.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=int, default=120, help="samples per measurement")
    parser.add_argument("--workers", type=int, default=2, help="processes for the parallel run")
    parser.add_argument("--output", type=Path, default=RESULTS / "synth.json", help="JSON to write")


def run(args: argparse.Namespace) -> int:
    from bench.machine import machine_info
    from handtex.command_line import reproducing_command
    from training.synth.generate import iter_samples
    from training.synth.skin import relative_luminance

    rows = []
    samples = []
    for workers in (1, args.workers):
        start = time.perf_counter()
        batch, first = [], None
        for s in iter_samples(0, args.count, workers, desc=f"synth x{workers}"):
            batch.append(s)
            first = first or time.perf_counter()
        end = time.perf_counter()
        rows.append(
            {
                "workers": workers,
                "samples": args.count,
                "startup_s": round(first - start, 2),
                "steady_samples_per_s": round((args.count - 1) / (end - first), 2),
                "overall_samples_per_s": round(args.count / (end - start), 2),
            }
        )
        samples = batch
    visible = np.stack([s.keypoint_visible for s in samples])
    lum = [float(relative_luminance(s.texture[s.texture_mask]).mean()) for s in samples]
    result = {
        "machine": machine_info(),
        "command": reproducing_command(
            "python -m bench synth", add_arguments, args, ("count", "workers")
        ),
        "throughput": rows,
        "note": "startup: engine construction (and worker spawn) before the first sample",
        "keypoint_visible_rate": round(float(visible.mean()), 4),
        "keypoint_visible_rate_per_keypoint": np.round(visible.mean(0), 3).tolist(),
        "texture_mean_luminance": {
            "min": round(min(lum), 4),
            "max": round(max(lum), 4),
            "median": round(float(np.median(lum)), 4),
        },
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["throughput"], indent=2))
    return 0
