"""The fit's speed on real photos: analytic against forward-difference Jacobians, and numpy's
BLAS on one thread against the library's default.

Every hand the service's detector finds on the photos of `--root` (the format of
`../shared/realhands-dev`, read where they are, for measuring only) goes through the front end
and the keypoint regressor once; then the service's fit (`handtex.fit.HandFitter`) runs on
those same inputs in four modes, interleaved round by round so that load from other
processes hits them alike:
- `analytic, 1 BLAS thread`: the service's (`handtex.fit_jacobian`, `handtex.blas`);
- `analytic, BLAS default`;
- `differences, 1 BLAS thread`: all 61 perturbations in one batched call;
- `differences, BLAS default`: the fit before 2026-12-23.
Reports each mode's p50 / p90 ms per fit (the fastest round's) and its iterations, and how far
each mode's fitted 2D keypoints lie from the service's (pixels: the Jacobians agree, so the
fits must too). `--busy N` keeps N other cores busy meanwhile, as a service's other work does.
Writes bench/results/<output>.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import shlex
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
log = logging.getLogger("bench.fit_speed")
MODES = (
    ("analytic, 1 BLAS thread", True, 1),
    ("analytic, BLAS default", True, None),
    ("differences, 1 BLAS thread", False, 1),
    ("differences, BLAS default", False, None),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--root", type=Path, default=Path("../shared/realhands-dev"))
    parser.add_argument("--model-dir", type=Path, default=Path("models"))
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds per mode")
    parser.add_argument(
        "--busy",
        type=int,
        default=0,
        help="processes that spin on a core each while the fits are timed (what a service's "
        "other work does to BLAS threads); 0: none",
    )
    parser.add_argument("--output", default="fit_speed", help="results file stem")


def _spin() -> None:
    """A busy core (the `--busy` processes)."""
    while True:
        pass


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from threadpoolctl import threadpool_info, threadpool_limits
    from tqdm import tqdm

    from bench.machine import onnx_machine_info
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline, hand_side, size_of
    from handtex.runtime.real_photos import load_index, read_photo

    try:
        entries = load_index(args.root)
    except FileNotFoundError as err:
        raise SystemExit(str(err)) from err
    default_threads = max(
        (lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"), default=1
    )
    models = load_models(args.model_dir)
    models.warm_up()
    pipeline = Pipeline(models)
    cases = []
    for e in tqdm(entries, desc="front end"):
        photo = read_photo(e["path"])
        size = size_of(photo)
        focal, _, k = pipeline.full_camera(size)
        for hand in pipeline.find_hands(photo, hands="all"):
            side = hand_side(hand, "auto")
            init = pipeline.keypoint_init(hand, side, size, focal)
            cases.append((hand.keypoints, k, pipeline.fit_world(hand, side), side, init))
    if not cases:
        raise SystemExit(f"no hand found on the photos of {args.root}")
    fitter = pipeline.fitter
    analytic = fitter.keypoint_jacobian
    ms = {name: [] for name, _, _ in MODES}
    iterations, keypoints = {}, {}
    spinners = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(args.busy)]
    for p in spinners:
        p.start()
    try:
        for _ in tqdm(range(args.rounds), desc="rounds"):
            for name, use_analytic, threads in MODES:
                threadpool_limits(limits=threads or default_threads, user_api="blas")
                fitter.keypoint_jacobian = analytic if use_analytic else None
                times, its, kps = [], [], []
                for kp, k, world, side, init in cases:
                    start = time.perf_counter()
                    fit = fitter.fit(kp, k, world=world, side=side, init=init)
                    times.append(1000.0 * (time.perf_counter() - start))
                    its.append(fit.iterations)
                    kps.append(fit.keypoints_2d)
                ms[name].append(times)
                iterations[name], keypoints[name] = float(np.mean(its)), np.stack(kps)
    finally:
        for p in spinners:
            p.terminate()
        fitter.keypoint_jacobian = analytic
        threadpool_limits(limits=1, user_api="blas")  # the core's setting (handtex.blas)
    service = keypoints[MODES[0][0]]
    report = {
        "command": "python -m bench fit-speed " + shlex.join(sys.argv[2:]),
        "machine": onnx_machine_info(),
        "hands": len(cases),
        "blas_default_threads": default_threads,
        "busy_processes": args.busy,
        "modes": {},
    }
    for name, rounds in ms.items():
        best = min(rounds, key=np.median)
        report["modes"][name] = {
            "p50_ms": round(float(np.median(best)), 2),
            "p90_ms": round(float(np.quantile(best, 0.9)), 2),
            "round_p50s_ms": [round(float(np.median(r)), 2) for r in rounds],
            "iterations_mean": round(iterations[name], 2),
            "max_px_from_service": float(np.abs(keypoints[name] - service).max()),
        }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(json.dumps(report, indent=2) + "\n")
    (RESULTS / f"{args.output}.md").write_text(markdown(report))
    log.info("wrote %s", RESULTS / f"{args.output}.md")
    return 0


def markdown(r: dict) -> str:
    m = r["machine"]
    lines = [
        "# The fit's speed on real photos (`python -m bench fit-speed`)",
        "",
        f"Command: `{r['command']}`",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, load {m['loadavg_1_5_15']} (1/5/15 min). "
        f"{r['hands']} hands the detector found on the photos; the same inputs in every mode, "
        f"interleaved; BLAS default: {r['blas_default_threads']} threads; "
        f"{r['busy_processes']} process(es) spinning on a core meanwhile (`--busy`).",
        "",
        "| mode | p50 ms | p90 ms | round p50s | iterations | max px from the service's |",
        "|---|---|---|---|---|---|",
    ]
    for name, v in r["modes"].items():
        lines.append(
            f"| {name} | {v['p50_ms']} | {v['p90_ms']} | {v['round_p50s_ms']} | "
            f"{v['iterations_mean']} | {v['max_px_from_service']:.2g} |"
        )
    return "\n".join(lines) + "\n"
