"""The HTTP service end to end: latency, throughput and where /reconstruct's time goes.

Two modes. With `--photos DIR` (bench/service_photos.py): /reconstruct on a folder of real
photos, with and without boxes, include=none and include=texture,overlay, beside MediaPipe
Hands on the same photos in the same run, with the committed photo as a second line; writes
bench/results/service.{json,md}. Without it, the load test below on the committed photo
(writes bench/results/service_load.{json,md}).

Starts `python -m service` in a subprocess (torch blocked, as users run it) on a free port
of 127.0.0.1 with the models of `--model-dir`, then, for each endpoint and each client count
in `--clients`, sends `--requests` requests from that many concurrent clients (threads, one
HTTP connection each) after `--warmup` untimed ones, and records p50/p90 latency (client
side) and requests per second (requests / wall time). /reconstruct sends the committed
example photo (tests/data/hand.jpg, 640x480) with its hand box (the detector skipped) and
without (the palm detector finds the hand), and returns everything (texture and overlay);
/complete-texture sends `--samples` random UV-RGB samples and gets a PNG back. A latency
ends when the whole response has arrived (the client's own parsing of it is not counted).
The server's own stage timings (its `Server-Timing` header, the same as the body's
`timings_ms`, the JSON's encoding included) give the share of /reconstruct time spent
outside the ONNX models and the fit (at one client, so no queueing is counted). Writes
bench/results/service_load.json and a table in service_load.md beside it.

Clients and server share the CPU: on a 2-core machine the client threads take a little of
it, so these are lower bounds of what the server alone would do.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

from bench.live_server import BLOCK_TORCH, PHOTO, PHOTO_META, LiveServer, free_port, server_timings

# The live server moved to bench.live_server (bench.service_photos needs it too, and imports
# nothing of this module); the tests and older scripts still import it from here.
__all__ = ["BLOCK_TORCH", "LiveServer", "add_arguments", "free_port", "run", "server_timings"]

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]
ONNX_STAGES = ("regressor", "completer", "palm_detector", "landmark_network", "keypoint_regressor")
MODEL_STAGES = (*ONNX_STAGES, "fit")  # the models and the fitting: the "inside" share
# The method's own numpy image work on the fitted mesh (rasterizing it, back-projecting the
# photo into UV, keeping the seen texels, drawing the overlay): outside the models, but not
# glue. The rest (decode, encode, crops, queueing) is the I/O share.
RENDER_STAGES = ("rasterize", "back_project", "keep_observed", "overlay")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bench import service_photos

    parser.add_argument(
        "--model-dir",
        type=Path,
        default=ROOT / "models",
        help="folder with regressor.onnx and texture_completer.onnx",
    )
    parser.add_argument("--requests", type=int, default=40, help="timed requests per row")
    parser.add_argument("--warmup", type=int, default=4, help="untimed requests per row")
    parser.add_argument("--clients", type=int, nargs="+", default=[1, 4], help="concurrent clients")
    parser.add_argument(
        "--samples", type=int, default=4000, help="UV-RGB samples per /complete-texture request"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="HANDTEX_THREADS for the server (default: all cores)",
    )
    parser.add_argument(
        "--note",
        action="append",
        default=[],
        help="a note for the results, e.g. what the models are",
    )
    parser.add_argument(
        "--output",
        type=Path,
        default=None,
        help="JSON file to write (and a .md beside it); default bench/results/service.json "
        "with --photos, else bench/results/service_load.json",
    )
    service_photos.add_arguments(parser)


def _percentile(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 2)


def run_clients(send, clients: int, requests: int, warmup: int) -> dict:
    """`send(http_client) -> response`, from `clients` threads -> a row. The latency is the
    time until the whole response has arrived (not what the client then does with it); the
    server's stage timings come from its `Server-Timing` header."""
    import httpx

    latencies: list[float] = []
    server: list[dict] = []
    errors: list[str] = []
    lock = threading.Lock()
    todo = iter(range(requests))

    def worker() -> None:
        with httpx.Client(timeout=120) as http:
            while True:
                with lock:
                    if next(todo, None) is None:
                        return
                start = time.perf_counter()
                try:
                    response = send(http)
                except Exception as err:  # noqa: BLE001 - counted, reported
                    with lock:
                        errors.append(repr(err))
                    continue
                ms = 1000 * (time.perf_counter() - start)
                timings = server_timings(response)
                with lock:
                    latencies.append(ms)
                    if timings:
                        server.append(timings)

    with httpx.Client(timeout=120) as http:
        for _ in range(warmup):
            send(http)
    start = time.perf_counter()
    threads = [threading.Thread(target=worker) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - start
    row = {
        "clients": clients,
        "requests": len(latencies),
        "errors": len(errors),
        "p50_ms": _percentile(latencies, 50),
        "p90_ms": _percentile(latencies, 90),
        "mean_ms": round(statistics.fmean(latencies), 2),
        "req_per_s": round(len(latencies) / wall, 2),
    }
    if errors:
        row["first_error"] = errors[0]
    if server:
        stages = sorted({k for t in server for k in t})
        row["server_ms_median"] = {
            k: round(statistics.median(t.get(k, 0.0) for t in server), 2) for k in stages
        }
        totals = [t["total"] for t in server]
        onnx = [sum(t.get(k, 0.0) for k in MODEL_STAGES) for t in server]
        row["outside_onnx_share"] = round(1 - sum(onnx) / sum(totals), 3)
        render = [sum(t.get(k, 0.0) for k in RENDER_STAGES) for t in server]
        row["render_share"] = round(sum(render) / sum(totals), 3)
        row["io_share"] = round(row["outside_onnx_share"] - row["render_share"], 3)
    return row


def run(args: argparse.Namespace) -> int:
    from bench.machine import machine_info

    if args.photos is not None:
        from bench import service_photos

        args.output = args.output or RESULTS / "service.json"
        return service_photos.run(args)
    args.output = args.output or RESULTS / "service_load.json"

    for name in ("regressor.onnx", "texture_completer.onnx"):
        if not (args.model_dir / name).is_file():
            print(f"error: {args.model_dir / name} not found (--model-dir)", file=sys.stderr)
            return 2
    photo = PHOTO.read_bytes()
    bbox = ",".join(str(v) for v in json.loads(PHOTO_META.read_text())["bbox"])
    rng = np.random.default_rng(0)
    payload = json.dumps(
        {
            "uv": np.round(rng.random((args.samples, 2)), 5).tolist(),
            "rgb": np.round(rng.random((args.samples, 3)), 5).tolist(),
        }
    )

    def reconstruct(http, fields):
        r = http.post(
            url + "/reconstruct", files={"image": ("hand.jpg", photo, "image/jpeg")}, data=fields
        )
        r.raise_for_status()
        return r

    def with_box(http):
        return reconstruct(http, {"bbox": bbox})

    def without_box(http):
        return reconstruct(http, {})

    def complete(http):
        r = http.post(
            url + "/complete-texture", content=payload, headers={"content-type": "application/json"}
        )
        r.raise_for_status()
        return r

    env = {"HANDTEX_THREADS": str(args.threads)} if args.threads else {}
    rows = []
    with LiveServer(args.model_dir, env) as server:
        url = server.url
        with __import__("httpx").Client() as http:
            info = http.get(url + "/v1/info").json()
        for endpoint, send in (
            ("/reconstruct", with_box),
            ("/reconstruct (no box)", without_box),
            ("/complete-texture", complete),
        ):
            for clients in args.clients:
                row = {
                    "endpoint": endpoint,
                    **run_clients(send, clients, args.requests, args.warmup),
                }
                print(json.dumps(row), flush=True)
                rows.append(row)
        rss = server.rss_bytes()
    single = next(r for r in rows if r["endpoint"] == "/reconstruct" and r["clients"] == 1)
    no_box = next(r for r in rows if r["endpoint"] == "/reconstruct (no box)" and r["clients"] == 1)
    models = info["models"]
    result = {
        "machine": machine_info(),
        "command": "python -m bench service " + " ".join(sys.argv[2:]),
        "models": {
            "dir": str(args.model_dir),
            "regressor": {k: models["regressor"][k] for k in ("file", "size_bytes", "sha256")}
            | {"provenance": models["regressor"]["metadata"].get("provenance")},
            "texture_completer": {
                k: models["texture_completer"][k] for k in ("file", "size_bytes", "sha256")
            },
        },
        "server": {
            "threads": models["threads"],
            "concurrency": info["concurrency"],
            "texture_samples": info["texture_samples"],
            "render_max_side": info["render_max_side"],
            "rss_mb_after": round(rss / 2**20),
        },
        "photo": {"file": str(PHOTO.relative_to(ROOT)), "size": [640, 480], "bbox": bbox},
        "complete_texture_samples": args.samples,
        "rows": rows,
        "reconstruct_outside_onnx_share": single.get("outside_onnx_share"),
        "reconstruct_no_box_outside_onnx_share": no_box.get("outside_onnx_share"),
        "frontend": {k: models[k]["file"] for k in ("palm_detector", "hand_landmarks")},
        "notes": args.note,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    args.output.with_suffix(".md").write_text(markdown(result))
    print(f"wrote {args.output} and {args.output.with_suffix('.md')}")
    return 0


def markdown(result: dict) -> str:
    m = result["machine"]
    lines = [
        "# Service latency (generated by `python -m bench service`)",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, load {m.get('loadavg_1_5_15')}; server "
        f"threads {result['server']['threads'] or 'all'}, concurrency "
        f"{result['server']['concurrency']}; clients share the CPU.",
        "",
        "| endpoint | clients | p50 ms | p90 ms | req/s | errors |",
        "|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        lines.append(
            f"| {r['endpoint']} | {r['clients']} | {r['p50_ms']} | {r['p90_ms']} | "
            f"{r['req_per_s']} | {r['errors']} |"
        )
    for endpoint, key in (
        ("/reconstruct", "reconstruct_outside_onnx_share"),
        ("/reconstruct (no box)", "reconstruct_no_box_outside_onnx_share"),
    ):
        single = next(
            (r for r in result["rows"] if r["endpoint"] == endpoint and r["clients"] == 1), None
        )
        if single is None:
            continue
        lines += ["", f"{endpoint}, one client, server-side median ms per stage:", ""]
        lines += [f"- {k}: {v}" for k, v in single.get("server_ms_median", {}).items()]
        share = result.get(key)
        if share is not None:
            lines += [
                "",
                f"Share of {endpoint} server time outside the models and the fit "
                f"({', '.join(MODEL_STAGES)}): {share:.1%} (one client): "
                f"{single['render_share']:.1%} the mesh's image work "
                f"({', '.join(RENDER_STAGES)}), {single['io_share']:.1%} I/O "
                "(decode, crops, encode, queue).",
            ]
    lines.append("")
    lines += (
        ["Notes:", ""]
        + [f"- {n}" for n in result["notes"]]
        + [
            f"- photo {result['photo']['file']} ({result['photo']['size'][0]}x"
            f"{result['photo']['size'][1]}), texture and overlay included; /complete-texture: "
            f"{result['complete_texture_samples']} random samples, PNG answer",
        ]
    )
    return "\n".join(lines) + "\n"
