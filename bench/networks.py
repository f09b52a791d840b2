"""The front end's two networks alone: our ONNX graphs in onnxruntime against LiteRT/XNNPACK.

For the palm detector and the landmark network, on the same fixed inputs
(`handtex.assets.build_mediapipe.parity_inputs`), times per call:
- `litert`: the original `.tflite` from the pinned wheel in LiteRT (XNNPACK, `--threads`),
  batch 1, so B crops are B invokes;
- `ort[NAME]`: the ONNX graph of each `--frontend-dir` (NAME=DIR; the committed models/mediapipe
  by default, several to compare conversions) in onnxruntime as the service opens it
  (`handtex.runtime.models.onnx_session`), all B crops in one call;
- `ort[NAME] split`: the B crops in two halves run at once on two threads, each on a session
  with half the intra-op threads (whether two small calls overlap better than one batched
  call on 2 cores).
Methods are interleaved call by call (rotated order, `--pause` between calls, so a runtime's
spinning threads are idle before the next one), so load from other processes hits them alike;
compare within one run. Also checks each ONNX graph's outputs against LiteRT's (max |diff|).
Writes bench/results/<output>.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]
log = logging.getLogger("bench.networks")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--frontend-dir",
        action="append",
        default=[],
        metavar="NAME=DIR",
        help="ONNX graphs to time (repeat to compare); default committed=models/mediapipe",
    )
    parser.add_argument(
        "--wheel",
        type=Path,
        default=ROOT / ".venv" / "wheels",
        help="the pinned mediapipe wheel or its folder (the .tflite originals)",
    )
    parser.add_argument("--threads", type=int, default=2, help="threads of each runtime")
    parser.add_argument("--repeats", type=int, default=40, help="timed calls per method")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 4], help="crops per call (B)")
    parser.add_argument("--pause", type=float, default=0.01, help="seconds between two calls")
    parser.add_argument(
        "--startup",
        type=int,
        default=0,
        help="also time load_models N times without and with the optimised-graph cache",
    )
    parser.add_argument("--model-dir", type=Path, default=ROOT / "models")
    parser.add_argument("--note", action="append", default=[], help="a note for the results")
    parser.add_argument("--output", default="networks", help="results file stem")


def litert_runner(tflite_bytes: bytes, threads: int):
    """A callable that runs `images` (B, S, S, 3) uint8 through LiteRT one at a time, as
    MediaPipe feeds it (float in [0, 1])."""
    from ai_edge_litert.interpreter import Interpreter

    interp = Interpreter(model_content=tflite_bytes, num_threads=threads)
    interp.allocate_tensors()
    index = interp.get_input_details()[0]["index"]
    outs = [o["index"] for o in interp.get_output_details()]

    def run(images: np.ndarray) -> list[list[np.ndarray]]:
        results = []
        for image in images:
            interp.set_tensor(index, (image[None].astype(np.float32) / 255.0))
            interp.invoke()
            results.append([interp.get_tensor(i) for i in outs])
        return results

    return run


def split_runner(path: Path, threads: int):
    """The crops in two halves on two threads at once, each half on its own session."""
    from handtex.runtime.models import onnx_session

    half = max(1, threads // 2)
    sessions = [onnx_session(path, half) for _ in range(2)]
    pool = ThreadPoolExecutor(2, thread_name_prefix="bench-split")

    def run(images: np.ndarray):
        if len(images) < 2:
            return sessions[0].run(None, {"image": images})
        k = (len(images) + 1) // 2
        parts = [images[:k], images[k:]]
        futures = [
            pool.submit(s.run, None, {"image": p}) for s, p in zip(sessions, parts, strict=True)
        ]
        return [f.result() for f in futures]

    return run


def time_startup(model_dir: Path, threads: int, repeats: int) -> dict:
    """ms to open every model of `model_dir` (and the front end): optimised at each load
    against read from a warm optimised-graph cache, interleaved."""
    import tempfile

    from handtex.runtime.models import load_models

    with tempfile.TemporaryDirectory(prefix="handtex-ort-cache-") as cache:
        load_models(model_dir, threads, cache_dir=cache)  # fills the cache
        times: dict[str, list[float]] = {"optimised at load": [], "from the cache": []}
        for r in range(repeats):
            order = list(times)[r % 2 :] + list(times)[: r % 2]
            for name in order:
                start = time.perf_counter()
                load_models(
                    model_dir, threads, cache_dir=cache if name == "from the cache" else None
                )
                times[name].append(1000.0 * (time.perf_counter() - start))
    out = {
        k: {"p50_ms": round(float(np.median(v)), 1), "min_ms": round(min(v), 1)}
        for k, v in times.items()
    }
    log.info("startup %s", out)
    return out


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from bench.machine import load_average, onnx_machine_info
    from handtex.assets import build_mediapipe as bm
    from handtex.runtime.models import onnx_session

    dirs = dict(d.split("=", 1) for d in args.frontend_dir) or {
        "committed": str(ROOT / "models" / "mediapipe")
    }
    wheel = bm.find_wheel(args.wheel) if args.wheel.is_dir() else args.wheel
    load_before = load_average()
    report = {"threads": args.threads, "repeats": args.repeats, "dirs": dirs, "models": {}}
    for model in bm.MODELS:
        data = bm.read_tflite(wheel, model)
        images = bm.parity_inputs(model.input_size)
        litert = litert_runner(data, args.threads)
        ref = bm.litert_outputs(data, images, model, args.threads)
        methods, parity = {}, {}
        for name, folder in dirs.items():
            path = Path(folder) / model.onnx_file
            session = onnx_session(path, args.threads)
            names = [o.name for o in model.outputs]
            outs = dict(zip(names, session.run(names, {"image": images}), strict=True))
            parity[name] = {k: float(np.abs(outs[k] - ref[k]).max()) for k in ref}
            methods[f"ort[{name}]"] = lambda x, s=session: s.run(None, {"image": x})
            methods[f"ort[{name}] split"] = split_runner(path, args.threads)
        methods["litert"] = litert
        rows = {}
        for b in args.batch:
            x = np.resize(images, (b, *images.shape[1:]))
            times: dict[str, list[float]] = {m: [] for m in methods}
            names = [m for m in methods if b > 1 or not m.endswith("split")]
            for m in names:  # warm-up: first calls allocate
                methods[m](x)
            for r in range(args.repeats):
                k = r % len(names)
                for m in names[k:] + names[:k]:
                    time.sleep(args.pause)
                    start = time.perf_counter()
                    methods[m](x)
                    times[m].append(1000.0 * (time.perf_counter() - start))
            rows[b] = {
                m: {
                    "p50_ms": round(float(np.median(t)), 3),
                    "min_ms": round(float(np.min(t)), 3),
                    "p50_ms_per_crop": round(float(np.median(t)) / b, 3),
                }
                for m, t in times.items()
                if t
            }
            log.info("%s B=%d %s", model.name, b, {m: v["p50_ms"] for m, v in rows[b].items()})
        report["models"][model.name] = {"max_abs_diff_vs_litert": parity, "batches": rows}
    if args.startup:
        report["startup"] = time_startup(args.model_dir, args.threads, args.startup)
    report["machine"] = onnx_machine_info() | {
        "loadavg_before": load_before,
        "loadavg_after": load_average(),
    }
    report["command"] = "python -m bench networks " + shlex.join(sys.argv[2:])
    report["notes"] = args.note
    out = RESULTS / f"{args.output}.json"
    out.write_text(json.dumps(report, indent=2) + "\n")
    out.with_suffix(".md").write_text(markdown(report))
    log.info("wrote %s and %s", out, out.with_suffix(".md"))
    return 0


def markdown(report: dict) -> str:
    m = report["machine"]
    lines = [
        "# The front end's networks, our ONNX in onnxruntime vs LiteRT "
        "(`python -m bench networks`)",
        "",
        f"Command: `{report['command']}`",
        "",
        f"Machine: {m.get('cpu')}, {m.get('cores')} cores, load {m['loadavg_before']} before, "
        f"{m['loadavg_after']} after (over 2 on 2 cores: shared with other processes; compare "
        f"within this file). {report['threads']} threads per runtime, {report['repeats']} calls "
        "per method, interleaved. Graphs: "
        + ", ".join(f"{k} = {v}" for k, v in report["dirs"].items())
        + ".",
        "",
        "| network | B | method | p50 ms per call | min ms | p50 ms per crop |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in report["models"].items():
        for b, methods in r["batches"].items():
            for meth, t in methods.items():
                lines.append(
                    f"| {name} | {b} | {meth} | {t['p50_ms']} | {t['min_ms']} | "
                    f"{t['p50_ms_per_crop']} |"
                )
    if report.get("startup"):
        lines += [
            "",
            "Opening every model of the service (`load_models`), ms:",
            "",
            "| | p50 | min |",
            "|---|---|---|",
        ]
        lines += [f"| {k} | {v['p50_ms']} | {v['min_ms']} |" for k, v in report["startup"].items()]
    lines += ["", "Max |diff| against LiteRT on the parity inputs:", ""]
    for name, r in report["models"].items():
        for graph, diffs in r["max_abs_diff_vs_litert"].items():
            shown = ", ".join(f"{k} {v:.2e}" for k, v in diffs.items())
            lines.append(f"- {name} [{graph}]: {shown}")
    if report["notes"]:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in report["notes"]]
    return "\n".join(lines) + "\n"
