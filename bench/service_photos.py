"""`bench service --photos DIR`: /reconstruct on a folder of real photos beside MediaPipe Hands.

The photos (a folder in the format of `../shared/realhands-dev`: INDEX.json and the photos it
names, read where they are, never copied) go through `python -m service` (a `LiveServer`,
torch blocked) as users send them: the file's bytes in a multipart upload, without a box
(the palm detector finds the hand) and, where INDEX.json has one, with the box; each in two
modes, `include=none` (the mesh, camera and parameters) and `include=texture,overlay` (the
full response). In the same run MediaPipe Hands (the pinned mediapipe==0.10.21 wheel, legacy
solution, static-image mode, in its own TFLite/XNNPACK runtime) runs on the same photos in a
worker process under the side environment .venv-mediapipe (`make venv-mediapipe`; without it
the rest still runs and the report says how to get it).

Interleaving: for each photo, MediaPipe and every (server, mode, box) request run one after
the other, in an order rotated from photo to photo, with a short pause between them so that
a runtime's spinning worker threads have stopped before the next one starts. Load from other
processes then hits every method alike, and the paired ratios (each photo's time over
MediaPipe's on the same photo, then the median) stay meaningful on a busy machine.

Several servers can run in one bench (`--server NAME:VAR=VALUE,...`, e.g. the front end
before and after a converter change via HANDTEX_FRONTEND_DIR); each is a separate process
and only one computes at a time.

Reported per row: p50/p90 of the client latency (until the whole response has arrived), the
server's own total, the ratio of the p50 to MediaPipe's p50 on the same photos and the median
paired ratio, and the server's stage p50s (its Server-Timing header). MediaPipe's time is
`Hands.process` on the decoded photo; its decode (Pillow, as the service decodes an upload)
is reported beside it. The committed single photo (tests/data/hand.jpg, a 640x480 synthetic
render with a small hand) runs in the same loop as a second line, apart from the dev-set
figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger("bench.service")

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
WORKER = Path(__file__).resolve().parent / "mediapipe_worker.py"
MEDIAPIPE_PYTHON = ROOT / ".venv-mediapipe" / "bin" / "python"
MEDIAPIPE_HINT = (
    "`make venv-mediapipe` builds .venv-mediapipe from the pinned wheel in .venv/wheels "
    "(`make venv` fetches it) and its dependencies from PyPI; or pass --mediapipe-python"
)
# include= values of /reconstruct: the mesh alone, and the full response.
MODES = {"none": "none", "full": "texture,overlay"}
SINGLE = "single photo"  # the committed photo's rows, apart from the dev set's


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The --photos mode's own options (bench.service adds them to its parser)."""
    parser.add_argument(
        "--photos",
        type=Path,
        default=None,
        help="a folder in the format of ../shared/realhands-dev (INDEX.json + photos): "
        "time /reconstruct on its photos beside MediaPipe Hands instead of the one-photo "
        "load test",
    )
    parser.add_argument(
        "--repeat", type=int, default=3, help="--photos: passes over the photos (timed)"
    )
    parser.add_argument(
        "--pause",
        type=float,
        default=0.05,
        help="--photos: seconds between two requests, so the last runtime's threads are idle",
    )
    parser.add_argument(
        "--server",
        action="append",
        default=[],
        metavar="NAME[:VAR=VALUE,...]",
        help="--photos: a server to time, with its extra environment (repeat the option to "
        "compare, e.g. before:HANDTEX_FRONTEND_DIR=/tmp/old); default one, 'service'",
    )
    parser.add_argument(
        "--mediapipe-python",
        type=Path,
        default=MEDIAPIPE_PYTHON,
        help="--photos: the interpreter that has mediapipe==0.10.21 (the side venv)",
    )
    parser.add_argument(
        "--mediapipe-max-hands",
        type=int,
        default=1,
        help="--photos: MediaPipe's max_num_hands (1 matches /reconstruct's hands=one)",
    )


def parse_server(text: str) -> tuple[str, dict[str, str]]:
    """ "NAME:VAR=VALUE,VAR=VALUE" -> (NAME, {VAR: VALUE})."""
    name, _, rest = text.partition(":")
    env = {}
    for item in filter(None, rest.split(",")):
        var, sep, value = item.partition("=")
        if not sep or not var:
            raise SystemExit(f"--server {text!r}: write NAME:VAR=VALUE,VAR=VALUE")
        env[var] = value
    if not name:
        raise SystemExit(f"--server {text!r}: the name is missing")
    return name, env


@dataclass
class Photo:
    """One photo to send: its bytes, its box (or None) and which set it belongs to."""

    name: str
    path: Path
    data: bytes
    bbox: str | None
    dev_set: bool = True


def photos_of(folder: Path) -> list[Photo]:
    """The folder's photos (INDEX.json order) and the committed single photo at the end."""
    from bench.live_server import PHOTO, PHOTO_META
    from handtex.runtime.real_photos import load_index

    try:
        entries = load_index(folder)
    except FileNotFoundError as err:
        raise SystemExit(str(err)) from err
    out = []
    for e in entries:
        box = ",".join(f"{v:g}" for v in e["bbox"]) if e.get("bbox") else None
        out.append(Photo(e["image"], e["path"], e["path"].read_bytes(), box))
    box = ",".join(f"{v:g}" for v in json.loads(PHOTO_META.read_text())["bbox"])
    out.append(Photo(str(PHOTO.relative_to(ROOT)), PHOTO, PHOTO.read_bytes(), box, False))
    return out


class MediaPipeWorker:
    """bench/mediapipe_worker.py under the side venv's interpreter, one request at a time."""

    def __init__(self, python: Path, max_hands: int):
        self.python, self.max_hands = python, max_hands
        self.process: subprocess.Popen | None = None
        self.version = None

    def __enter__(self) -> MediaPipeWorker:
        self.process = subprocess.Popen(
            [str(self.python), str(WORKER), "--max-hands", str(self.max_hands)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,  # absl's and TFLite's start-up chatter
            text=True,
            cwd=ROOT,
        )
        hello = self.process.stdout.readline()
        if not hello:
            raise RuntimeError(f"{self.python} {WORKER.name} exited ({self.process.wait()})")
        self.version = json.loads(hello)["mediapipe"]
        return self

    def time(self, path: Path, repeat: int = 1) -> dict:
        self.process.stdin.write(json.dumps({"path": str(path), "repeat": repeat}) + "\n")
        self.process.stdin.flush()
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"the MediaPipe worker exited ({self.process.wait()})")
        return json.loads(line)

    def __exit__(self, *exc) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        try:
            self.process.stdin.write(json.dumps({"quit": True}) + "\n")
            self.process.stdin.close()
            self.process.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.process.kill()
            self.process.wait()


def mediapipe_available(python: Path) -> str | None:
    """None when `python` can import mediapipe, else why not (with how to get it)."""
    if not python.is_file():
        return f"{python} not found; {MEDIAPIPE_HINT}"
    probe = subprocess.run(
        [str(python), "-c", "import mediapipe"], capture_output=True, text=True, check=False
    )
    if probe.returncode != 0:
        return f"{python} cannot import mediapipe ({probe.stderr.strip()[-200:]}); {MEDIAPIPE_HINT}"
    return None


@dataclass
class Sample:
    """One timed request: which photo, the client latency, the server's stages."""

    photo: str
    ms: float
    ok: bool
    server: dict[str, float] = field(default_factory=dict)


def _p(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 2) if values else None


def summarise(samples: list[Sample], mediapipe: dict[str, float] | None) -> dict:
    """A row: p50/p90 over the answered requests, the server's total and stage p50s, and the
    ratios to MediaPipe on the same photos (`mediapipe`: photo -> its median ms)."""
    ok = [s for s in samples if s.ok]
    ms = [s.ms for s in ok]
    row = {
        "requests": len(samples),
        "answered": len(ok),
        "photos": len({s.photo for s in ok}),
        "p50_ms": _p(ms, 50),
        "p90_ms": _p(ms, 90),
        "server_total_p50_ms": _p([s.server.get("total", np.nan) for s in ok], 50),
    }
    stages = sorted({k for s in ok for k in s.server} - {"total"})
    row["stages_p50_ms"] = {
        k: round(statistics.median(s.server.get(k, 0.0) for s in ok), 2) for k in stages
    }
    if mediapipe and ok:
        same = [mediapipe[s.photo] for s in ok if s.photo in mediapipe]
        row["mediapipe_same_photos_p50_ms"] = _p(same, 50)
        row["ratio_p50_to_mediapipe"] = round(row["p50_ms"] / float(np.median(same)), 2)
        paired = [s.ms / mediapipe[s.photo] for s in ok if s.photo in mediapipe]
        row["ratio_paired_median"] = round(float(np.median(paired)), 2)
    return row


def run(args: argparse.Namespace) -> int:
    import httpx

    from bench.live_server import LiveServer, server_timings
    from bench.machine import load_average, machine_info

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per request otherwise
    photos = photos_of(args.photos)
    servers = [parse_server(s) for s in args.server] or [("service", {})]
    if args.threads:
        servers = [(n, {"HANDTEX_THREADS": str(args.threads), **e}) for n, e in servers]
    missing = mediapipe_available(args.mediapipe_python)
    if missing:
        log.warning("MediaPipe Hands is not timed: %s", missing)
    load_before = load_average()

    # (row key) -> samples; a row key is (server, mode, "box" / "no box", set)
    samples: dict[tuple, list[Sample]] = {}
    mp_ms: dict[str, list[float]] = {}
    mp_decode: list[float] = []
    mp_hands: dict[str, int] = {}
    infos = {}
    from contextlib import ExitStack

    with ExitStack() as stack:
        live = {}
        for name, env in servers:
            log.info("starting server %s %s", name, env or "")
            live[name] = stack.enter_context(LiveServer(args.model_dir, env))
        http = stack.enter_context(httpx.Client(timeout=120))
        for name, server in live.items():
            infos[name] = http.get(server.url + "/v1/info").json()
        worker = None
        if not missing:
            worker = stack.enter_context(
                MediaPipeWorker(args.mediapipe_python, args.mediapipe_max_hands)
            )

        def send(server: str, photo: Photo, mode: str, box: bool) -> Sample:
            fields = {"include": MODES[mode]}
            if box:
                fields["bbox"] = photo.bbox
            start = time.perf_counter()
            r = http.post(
                live[server].url + "/reconstruct",
                files={"image": (photo.path.name, photo.data, "application/octet-stream")},
                data=fields,
            )
            ms = 1000.0 * (time.perf_counter() - start)
            if r.status_code not in (200, 422):  # 422: no hand found, counted as unanswered
                raise RuntimeError(f"{server} {photo.name}: HTTP {r.status_code} {r.text[:300]}")
            return Sample(photo.name, ms, r.status_code == 200, server_timings(r))

        def tasks(photo: Photo) -> list[tuple]:
            out = [("mediapipe",)] if worker is not None else []
            for server in live:
                for mode in MODES:
                    out.append((server, mode, False))
                    if photo.bbox:
                        out.append((server, mode, True))
            return out

        def do(task: tuple, photo: Photo, record: bool) -> None:
            if task[0] == "mediapipe":
                answer = worker.time(photo.path)
                if record:
                    mp_ms.setdefault(photo.name, []).extend(answer["process_ms"])
                    mp_hands[photo.name] = answer["hands"]
                    if photo.dev_set:
                        mp_decode.append(answer["decode_ms"])
                return
            server, mode, box = task
            sample = send(server, photo, mode, box)
            if record:
                key = (server, mode, "box" if box else "no box", photo.dev_set)
                samples.setdefault(key, []).append(sample)

        from tqdm import tqdm

        for photo in tqdm(photos[:2], desc="warm-up"):  # first requests allocate
            for task in tasks(photo):
                do(task, photo, record=False)
        turn = 0
        for rep in range(args.repeat):
            for photo in tqdm(photos, desc=f"pass {rep + 1}/{args.repeat}"):
                todo = tasks(photo)
                turn += 1
                k = turn % len(todo)
                for task in todo[k:] + todo[:k]:
                    time.sleep(args.pause)
                    do(task, photo, record=True)
        rss = {name: round(server.rss_bytes() / 2**20) for name, server in live.items()}

    mp_median = {p: float(np.median(v)) for p, v in mp_ms.items()}
    dev_names = {p.name for p in photos if p.dev_set}
    box_names = {p.name for p in photos if p.dev_set and p.bbox}
    rows = []
    for (server, mode, box, dev_set), group in samples.items():
        rows.append(
            {
                "server": server,
                "set": "dev" if dev_set else SINGLE,
                "include": MODES[mode],
                "box": box,
                **summarise(group, mp_median),
            }
        )
    mediapipe = None
    if mp_ms:
        dev = [v for p, v in mp_median.items() if p in dev_names]
        every = [t for p, v in mp_ms.items() if p in dev_names for t in v]
        mediapipe = {
            "version": worker.version if worker else None,
            "max_num_hands": args.mediapipe_max_hands,
            "dev_p50_ms": _p(every, 50),
            "dev_p90_ms": _p(every, 90),
            "dev_box_photos_p50_ms": _p([mp_median[p] for p in box_names if p in mp_median], 50),
            "dev_decode_p50_ms": _p(mp_decode, 50),
            "dev_photos_with_a_hand": sum(1 for p in dev_names if mp_hands.get(p)),
            "dev_photos": len(dev),
            "single_photo_p50_ms": _p(
                [t for p, v in mp_ms.items() if p not in dev_names for t in v], 50
            ),
        }
    result = {
        "machine": machine_info() | {"loadavg_before": load_before},
        "command": "python -m bench service " + shlex.join(sys.argv[2:]),
        "photos": str(args.photos),
        "dev_photos": len(dev_names),
        "dev_photos_with_box": len(box_names),
        "repeat": args.repeat,
        "servers": {
            name: {
                "env": env,
                "threads": infos[name]["models"]["threads"],
                "concurrency": infos[name]["concurrency"],
                "texture_samples": infos[name]["texture_samples"],
                "onnxruntime": infos[name]["models"]["onnxruntime"],
                "frontend_sha256": {
                    k: infos[name]["models"][k]["sha256"][:12]
                    for k in ("palm_detector", "hand_landmarks")
                },
                "rss_mb_after": rss[name],
            }
            for name, env in servers
        },
        "mediapipe": mediapipe,
        "mediapipe_missing": missing,
        "rows": rows,
        "notes": args.note,
    }
    out = args.output
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    out.with_suffix(".md").write_text(markdown(result))
    log.info("wrote %s and %s", out, out.with_suffix(".md"))
    return 0


def markdown(result: dict) -> str:
    """The report: the rows against MediaPipe, then each row's stage p50s."""
    m = result["machine"]
    mp = result["mediapipe"]
    lines = [
        "# /reconstruct on real photos beside MediaPipe Hands (`python -m bench service --photos`)",
        "",
        f"Command: `{result['command']}`",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, load {m.get('loadavg_before')} before and "
        f"{m.get('loadavg_1_5_15')} after (1/5/15 min; over 2 on 2 cores means other "
        "processes shared the CPU: compare within this file, by the ratios). "
        f"{result['dev_photos']} dev photos ({result['dev_photos_with_box']} with a box), "
        f"{result['repeat']} passes, interleaved photo by photo.",
        "",
    ]
    if mp:
        lines += [
            f"MediaPipe Hands {mp['version']} (legacy solution, static images, "
            f"max_num_hands={mp['max_num_hands']}, TFLite/XNNPACK), `process` on the decoded "
            f"photo: p50 {mp['dev_p50_ms']} ms, p90 {mp['dev_p90_ms']} ms; found a hand on "
            f"{mp['dev_photos_with_a_hand']}/{mp['dev_photos']} photos; its decode p50 "
            f"{mp['dev_decode_p50_ms']} ms (not counted); the single photo "
            f"{mp['single_photo_p50_ms']} ms.",
            "",
        ]
    else:
        lines += [f"MediaPipe Hands not timed: {result['mediapipe_missing']}", ""]
    lines += [
        "| server | photos | include | box | answered | p50 ms | p90 ms | server p50 | "
        "x MediaPipe (p50) | x MediaPipe (paired) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    order = sorted(
        result["rows"], key=lambda r: (r["set"] != "dev", r["server"], r["box"], r["include"])
    )
    for r in order:
        lines.append(
            f"| {r['server']} | {r['set']} | {r['include']} | {r['box']} | "
            f"{r['answered']}/{r['requests']} | {r['p50_ms']} | {r['p90_ms']} | "
            f"{r['server_total_p50_ms']} | {r.get('ratio_p50_to_mediapipe', '-')} | "
            f"{r.get('ratio_paired_median', '-')} |"
        )
    dev = [r for r in order if r["set"] == "dev"]
    stages = sorted({k for r in dev for k in r["stages_p50_ms"]})
    lines += [
        "",
        "Server stage p50s (ms, dev photos):",
        "",
        "| stage | " + " | ".join(f"{r['server']} {r['include']} {r['box']}" for r in dev) + " |",
        "|---|" + "---|" * len(dev),
    ]
    for k in stages:
        lines.append(
            f"| {k} | " + " | ".join(str(r["stages_p50_ms"].get(k, "-")) for r in dev) + " |"
        )
    lines += ["", "Servers:", ""]
    for name, s in result["servers"].items():
        lines.append(
            f"- {name}: env {s['env'] or '{}'}, threads {s['threads'] or 'all'}, concurrency "
            f"{s['concurrency']}, onnxruntime {s['onnxruntime']}, front end "
            f"{s['frontend_sha256']}, RSS {s['rss_mb_after']} MB"
        )
    lines += [
        "",
        "Latency: from sending the upload until the whole response has arrived (client side, "
        "same machine); 'server p50': the server's own total (Server-Timing). Ratios: the row's "
        "p50 over MediaPipe's p50 on the same photos, and the median over requests of each "
        "request's time over MediaPipe's median on its photo. A photo on which no hand was "
        "found (HTTP 422) is left out of its row.",
    ]
    if result["notes"]:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in result["notes"]]
    return "\n".join(lines) + "\n"
