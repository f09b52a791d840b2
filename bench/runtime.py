"""Inference latency: onnxruntime against torch eager for the regressor and the texture completer.

Exports both graphs into a temporary directory (`export.onnx_export`) and times each model in
onnxruntime (CPUExecutionProvider, graph optimisation ORT_ENABLE_ALL, `--threads` intra-op
threads, 1 inter-op thread) and in torch eager (`torch.set_num_threads(--threads)`,
`torch.inference_mode`) on the same inputs: the `default` regressor from `--regressor`
(random weights if that file is missing) at each `--batch`, the completer from
`--completer` at each `--lengths` (B = 1), and the `hamer-h` preset (random weights) in torch
eager only at B = 1 (its ONNX export needs external data and minutes, so it is skipped).
Writes p50/p90 per row, with the machine description, to bench/results/runtime.json and a
short table to runtime.md. `--precision` adds fp16 / int8 (dynamic quantisation) onnxruntime
rows with their accuracy delta against fp32 (`export.precision`).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.machine import timed_runs

RESULTS = Path(__file__).resolve().parent / "results"
DEFAULT_COMPLETER = Path("models/texture_completer.pt")
DEFAULT_REGRESSOR = Path("models/regressor.pt")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--threads", type=int, default=2, help="torch and ORT intra-op threads")
    parser.add_argument("--repeats", type=int, default=20, help="timed runs per row")
    parser.add_argument("--warmup", type=int, default=3, help="untimed runs first")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8], help="regressor B")
    parser.add_argument(
        "--lengths",
        type=int,
        nargs="+",
        default=[200, 1000, 5000, 20000],
        help="completer sample counts L (B = 1)",
    )
    parser.add_argument(
        "--regressor",
        type=Path,
        default=DEFAULT_REGRESSOR,
        help="trained `default` regressor (save_regressor's file); random "
        "weights when it does not exist (latency does not depend on "
        "them, the fp16/int8 accuracy deltas do)",
    )
    parser.add_argument(
        "--completer",
        type=Path,
        default=DEFAULT_COMPLETER,
        help="completer checkpoint (save_completer's file)",
    )
    parser.add_argument(
        "--hamer-repeats",
        type=int,
        default=3,
        help="timed torch runs of hamer-h at B=1 (0 skips it)",
    )
    parser.add_argument(
        "--precision",
        nargs="*",
        default=[],
        choices=["fp16", "int8"],
        help="extra onnxruntime variants, with accuracy delta vs fp32",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="5 repeats, 1 warmup, L 200 and 1000, B = 1, no hamer-h",
    )
    parser.add_argument(
        "--output",
        type=Path,
        default=RESULTS / "runtime.json",
        help="JSON to write (and a .md beside it)",
    )


def ort_session(path: Path, threads: int):
    """An onnxruntime CPU session: ORT_ENABLE_ALL, `threads` intra-op, 1 inter-op thread."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def time_fn(fn: Callable[[], object], repeats: int, warmup: int) -> dict[str, float]:
    """p50/p90 (ms) of `repeats` timed calls of `fn` after `warmup` untimed ones."""
    times = timed_runs(fn, repeats, warmup)
    return {
        "p50_ms": round(float(np.percentile(times, 50)), 3),
        "p90_ms": round(float(np.percentile(times, 90)), 3),
    }


def _row(model: str, runtime: str, batch: int, samples: int | None, t: dict, **extra) -> dict:
    row = {"model": model, "runtime": runtime, "batch": batch, "samples": samples, **t, **extra}
    print(json.dumps(row), flush=True)
    return row


def bench_regressor(args, tmp: Path, rows: list[dict]) -> dict:
    import torch

    from export.onnx_export import export_regressor
    from export.parity import random_crops
    from training.models.regressor import ONNX_INPUT_NAME, ExportableRegressor, Regressor

    torch.manual_seed(0)
    trained = args.regressor.exists()
    if trained:
        from training.regressor_loop import load_regressor

        model = load_regressor(args.regressor)
        if model.preset.name != "default":
            raise SystemExit(
                f"--regressor {args.regressor} is a {model.preset.name!r} "
                "regressor; this bench times the `default` preset"
            )
    else:
        model = Regressor("default").eval()
    path = export_regressor(model, tmp / "regressor.onnx")
    sess = ort_session(path, args.threads)
    wrapped = ExportableRegressor(model).eval()
    for b in args.batch:
        crops = random_crops(b, seed=b)
        x = torch.from_numpy(crops)
        t_ort = time_fn(
            lambda: sess.run(None, {ONNX_INPUT_NAME: crops}),  # noqa: B023
            args.repeats,
            args.warmup,
        )
        rows.append(_row("regressor-default", "onnxruntime", b, None, t_ort, precision="fp32"))
        with torch.inference_mode():
            t_torch = time_fn(lambda: wrapped(x), args.repeats, args.warmup)  # noqa: B023
        rows.append(_row("regressor-default", "torch", b, None, t_torch, precision="fp32"))
    n_params = sum(p.numel() for p in model.parameters())
    return {"model": model, "path": path, "params": n_params, "trained": trained}


def bench_completer(args, tmp: Path, rows: list[dict]) -> dict:
    """The completer at each L: the network alone in onnxruntime and in torch on the same
    feed, and for a residual completer (one that reads classical fills) also its fills alone
    (numpy), the fills then the whole graph (the service before 2026-12-24) and the fills on
    a helper thread beside the graph's first part (the service since:
    `handtex.runtime.models.Models.start_complete`)."""
    import torch

    from export.onnx_export import export_completer
    from export.parity import padded_samples
    from handtex.completer_inputs import SAMPLE_INPUTS, graph_feed, graph_fills, sample_feed
    from handtex.runtime.models import load_completer_parts, model_file, onnx_session
    from training.stages.warmup import load_completer

    model = load_completer(args.completer)
    path = export_completer(model, tmp / "texture_completer.onnx")
    sess = ort_session(path, args.threads)
    file = model_file(path, sess)
    residual = len(file.inputs) > len(SAMPLE_INPUTS)
    parts = load_completer_parts(file, args.threads) if residual else None
    # the service's own session options for the two ways it completes (no spinning, as
    # the parts' first part runs), so the two rows differ only in the overlap
    whole = onnx_session(path, args.threads)

    def fills(uv, rgb, valid):
        return graph_fills(file.inputs, uv, rgb, valid, 224, file.metadata)

    def overlapped(uv, rgb, valid):
        return parts.start(sample_feed(uv, rgb, valid), fills, uv, rgb, valid)()

    for length in args.lengths:
        uv, rgb, valid, _ = padded_samples(1, length, seed=length)
        feeds = graph_feed(file.inputs, uv, rgb, valid, 224, file.metadata)
        tensors = [torch.from_numpy(feeds[n]) for n in model.input_names]
        t_ort = time_fn(lambda: sess.run(None, feeds), args.repeats, args.warmup)  # noqa: B023
        rows.append(_row("texture_completer", "onnxruntime", 1, length, t_ort, precision="fp32"))
        with torch.inference_mode():
            t_torch = time_fn(lambda: model(*tensors), args.repeats, args.warmup)  # noqa: B023
        rows.append(_row("texture_completer", "torch", 1, length, t_torch, precision="fp32"))
        if not residual:
            continue
        t = time_fn(lambda: fills(uv, rgb, valid), args.repeats, args.warmup)  # noqa: B023
        rows.append(_row("texture_completer", "its fills (numpy)", 1, length, t))
        t = time_fn(
            lambda: whole.run(None, graph_feed(file.inputs, uv, rgb, valid, 224, file.metadata)),  # noqa: B023
            args.repeats,
            args.warmup,
        )
        rows.append(_row("texture_completer", "fills, then onnxruntime", 1, length, t))
        if parts is not None:
            t = time_fn(lambda: overlapped(uv, rgb, valid), args.repeats, args.warmup)  # noqa: B023
            rows.append(_row("texture_completer", "fills beside its first part", 1, length, t))
    n_params = sum(p.numel() for p in model.parameters())
    return {"model": model, "path": path, "params": n_params}


def bench_hamer(args, rows: list[dict]) -> dict | None:
    if args.hamer_repeats <= 0:
        return None
    import torch

    from export.parity import random_crops
    from training.models.regressor import ExportableRegressor, Regressor

    start = time.perf_counter()
    torch.manual_seed(0)
    model = ExportableRegressor(Regressor("hamer-h").eval()).eval()
    build_s = time.perf_counter() - start
    x = torch.from_numpy(random_crops(1, seed=1))
    with torch.inference_mode():
        t = time_fn(lambda: model(x), args.hamer_repeats, 1)
    rows.append(_row("regressor-hamer-h", "torch", 1, None, t, precision="fp32"))
    n_params = sum(p.numel() for p in model.parameters())
    return {"params": n_params, "build_s": round(build_s, 1)}


def bench_precision(args, reg: dict, comp: dict, tmp: Path, rows: list[dict]) -> None:
    from export.parity import padded_samples, random_crops
    from export.precision import completer_delta, convert, regressor_delta
    from training.models.regressor import ONNX_INPUT_NAME

    for precision in args.precision:
        for info, name in ((reg, "regressor-default"), (comp, "texture_completer")):
            out = convert(
                info["path"], tmp / f"{Path(info['path']).stem}.{precision}.onnx", precision
            )
            sess = ort_session(out, args.threads)
            if name == "regressor-default":
                delta = regressor_delta(info["path"], out, threads=args.threads)
                for b in args.batch:
                    crops = random_crops(b, seed=b)
                    t = time_fn(
                        lambda: sess.run(None, {ONNX_INPUT_NAME: crops}),  # noqa: B023
                        args.repeats,
                        args.warmup,
                    )
                    rows.append(
                        _row(
                            name,
                            "onnxruntime",
                            b,
                            None,
                            t,
                            precision=precision,
                            accuracy_vs_fp32=delta,
                        )
                    )
            else:
                delta = completer_delta(info["path"], out, threads=args.threads)
                for length in args.lengths:
                    uv, rgb, valid, _ = padded_samples(1, length, seed=length)
                    feeds = {"uv": uv, "rgb": rgb, "valid": valid}
                    t = time_fn(
                        lambda: sess.run(None, feeds),  # noqa: B023
                        args.repeats,
                        args.warmup,
                    )
                    rows.append(
                        _row(
                            name,
                            "onnxruntime",
                            1,
                            length,
                            t,
                            precision=precision,
                            accuracy_vs_fp32=delta,
                        )
                    )


def speedups(rows: list[dict]) -> list[dict]:
    """torch p50 / onnxruntime p50 for each fp32 (model, batch, samples)."""
    out = []
    fp32 = [r for r in rows if r.get("precision", "fp32") == "fp32"]
    for r in fp32:
        if r["runtime"] != "onnxruntime":
            continue
        for t in fp32:
            key = ("model", "batch", "samples")
            if t["runtime"] == "torch" and all(t[k] == r[k] for k in key):
                out.append(
                    {
                        **{k: r[k] for k in key},
                        "torch_over_ort_p50": round(t["p50_ms"] / r["p50_ms"], 3),
                    }
                )
    return out


def write_markdown(result: dict, path: Path) -> None:
    lines = [
        "# Runtime latency (generated by `python -m bench runtime`)",
        "",
        f"Machine: {result['machine']['cpu']}, {result['machine']['cores']} cores; "
        f"threads {result['threads']}; {result['repeats']} repeats.",
        "",
        "| model | runtime | precision | B | L | p50 ms | p90 ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        samples = "" if r["samples"] is None else r["samples"]
        lines.append(
            f"| {r['model']} | {r['runtime']} | {r.get('precision', 'fp32')} | "
            f"{r['batch']} | {samples} | {r['p50_ms']} | {r['p90_ms']} |"
        )
    lines += ["", "Speed-up (torch p50 / onnxruntime p50, > 1 = onnxruntime faster):", ""]
    for s in result["speedups"]:
        lines.append(f"- {s['model']} B={s['batch']} L={s['samples']}: {s['torch_over_ort_p50']}")
    lines += ["", "Notes:", ""] + [f"- {n}" for n in result["notes"]]
    path.write_text("\n".join(lines) + "\n")


def run(args: argparse.Namespace) -> int:
    import onnxruntime as ort
    import torch

    from bench.machine import machine_info

    if args.quick:
        args.repeats, args.warmup, args.hamer_repeats = 5, 1, 0
        args.lengths, args.batch = [200, 1000], [1]
    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    start = time.perf_counter()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="bench-runtime-") as tmp_dir:
        tmp = Path(tmp_dir)
        reg = bench_regressor(args, tmp, rows)
        comp = bench_completer(args, tmp, rows)
        if args.precision:
            bench_precision(args, reg, comp, tmp, rows)
    hamer = bench_hamer(args, rows)
    cmd = (
        f"python -m bench runtime --threads {args.threads} --repeats {args.repeats} "
        f"--warmup {args.warmup}" + (" --quick" if args.quick else "")
    )
    if args.precision:
        cmd += " --precision " + " ".join(args.precision)
    trained = reg["trained"]
    notes = [
        (
            f"regressor-default: {args.regressor} (trained)"
            if trained
            else "regressor-default: preset `default` with RANDOM weights (no trained regressor "
            f"at {args.regressor})"
        )
        + "; latency does not depend on the weights",
        "regressor rows include the hand layer (ExportableRegressor in torch, the same graph "
        "exported to ONNX); input uint8 (B, 256, 256, 3)",
        f"texture_completer: {args.completer}, B = 1, all L samples valid; a residual "
        "completer's onnxruntime and torch rows time the network alone on a ready feed (its "
        "classical fills computed before), its other rows include the fills: 'fills, then "
        "onnxruntime' builds them and runs the whole graph, 'fills beside its first part' "
        "runs the exported parts with the fills on a helper thread (the service's way; both "
        "on HandTex's non-spinning sessions); every row feeds each sample as a token, where "
        "the service merges them per texel when the graph's handtex.token_side says so (the "
        "committed graph: 112, a median of 1345 tokens from the 3000 samples /reconstruct "
        "gives it on the dev photos; "
        "bench/results/completer_parts.md)",
        "regressor-hamer-h: random weights, torch eager only, B = 1; ONNX export skipped "
        "(~670M params needs external data and minutes to export)",
        "onnxruntime: CPUExecutionProvider, ORT_ENABLE_ALL, intra_op_num_threads = threads, "
        "inter_op_num_threads = 1, sequential; torch: set_num_threads(threads), "
        "set_num_interop_threads(1), inference_mode",
        "ORT vs torch, completer (profiled at L=5000, ORT profiler): the exported "
        "F.scaled_dot_product_attention with a bool mask becomes MatMul -> Add(mask) -> "
        "Softmax -> IsNaN -> Where(isnan, 0, p) per layer, two extra passes over the "
        "(B, 4, 49, L+1) attention matrix (Where + IsNaN = 39% of kernel time), while "
        "torch eager runs a fused SDPA kernel; ORT_ENABLE_ALL does not fuse this pattern "
        "into an Attention op; threads are equal (2). The exporter now removes those "
        "guards (export/graph_passes.py; safe because the never-masked null token means no "
        "row is fully masked; parity unchanged): before that pass ORT took 12.8 ms at "
        "L=1000 vs torch 11.5 ms, and 37.3 vs 16.9 ms at L=5000",
    ]
    if "fp16" in args.precision:
        notes.append(
            "fp16 (export.precision): CPUExecutionProvider has no fp16 kernel for most ops and "
            "wraps them in casts (fp32 compute), so fp16 rows are expected to be slower than "
            "fp32 here; the variant halves the file and weight memory (a GPU provider is "
            "where fp16 pays); its texture error is mostly the Fourier encoding of UV in fp16"
        )
    result = {
        "machine": machine_info(),
        "onnxruntime": ort.__version__,
        "command": cmd,
        "threads": args.threads,
        "repeats": args.repeats,
        "warmup": args.warmup,
        "params": {
            "regressor-default": reg["params"],
            "texture_completer": comp["params"],
            **({"regressor-hamer-h": hamer["params"]} if hamer else {}),
        },
        "random_weights": ["regressor-hamer-h"] + ([] if trained else ["regressor-default"]),
        "rows": rows,
        "speedups": speedups(rows),
        "notes": notes,
        "wall_s": round(time.perf_counter() - start, 1),
    }
    if hamer:
        result["hamer_build_s"] = hamer["build_s"]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    write_markdown(result, args.output.with_suffix(".md"))
    print(json.dumps(result["speedups"], indent=2))
    return 0
