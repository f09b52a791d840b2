"""Batch and video: images/s on a folder, frames/s tracking vs detecting, jitter, texture fill.

Four measurements, all through `python -m service.batch`'s code (the service's pipeline,
committed models, torch-free) on this machine's CPU:

1. folder: `python -m service.batch DIR --out TMP` as a subprocess (one command, as a user
   runs it) on a folder of links to the unlabelled real photos of `--photos` (research
   licences: read in place, never copied) plus one truncated JPEG, for each `--workers`
   count: images/s, p50/p90 ms per image, hands found, and the corrupt file's reason.
2. speed: a clip of the committed photo tests/data/hand.jpg moving (turned +-10 degrees and
   shifted +-40 px over `--frames` frames), with tracking (the detector once, then one
   landmark crop per frame) and with the detector on every frame (`track=False`): frames/s.
3. jitter: a still hand (one photo, fresh sensor noise of std `--noise` levels per frame,
   mp4 compressed): mean frame-to-frame motion of the 21 fitted keypoints, in pixels and per
   hand-box side, with and without smoothing; and on the moving clip, the smoothed
   keypoints' mean distance to the unsmoothed ones (what smoothing costs in lag).
4. texture fill: our hand, fitted to hand.jpg, rendered by the numpy rasterizer turning
   about its long axis (0 to `--turn` degrees) over a plain background; the track's UV
   coverage (share of the UV layout seen so far) per frame, against one frame alone.

Writes bench/results/batch.json and batch.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]
PHOTO = ROOT / "tests" / "data" / "hand.jpg"
PHOTOS = ROOT.parent / "shared" / "realhands-dev"
REAL_STILL = "mediapipe_google_samples/victory.jpg"  # one hand, upright, 418 x 418
FPS = 30.0
log = logging.getLogger("bench.batch")


# -- clips (also used by tests/test_batch_video.py) -------------------------------------------
def moving_frames(
    photo: np.ndarray, count: int, degrees: float = 10.0, shift: float = 40.0
) -> list[np.ndarray]:
    """`count` frames (H, W, 3) uint8 of `photo` turned by up to +-`degrees` about its centre
    and shifted by up to +-`shift` px, one sine period over the clip."""
    import cv2

    h, w = photo.shape[:2]
    frames = []
    for i in range(count):
        phase = 2.0 * np.pi * i / max(count, 1)
        m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), degrees * np.sin(phase), 1.0)
        m[:, 2] += (shift * np.sin(phase), 0.25 * shift * np.sin(2.0 * phase))
        frames.append(cv2.warpAffine(photo, m, (w, h), borderMode=cv2.BORDER_REFLECT))
    return frames


def still_frames(
    photo: np.ndarray, count: int, noise: float = 3.0, seed: int = 0
) -> list[np.ndarray]:
    """`count` copies of `photo` with fresh Gaussian noise (std `noise` levels) each."""
    rng = np.random.default_rng(seed)
    return [
        np.clip(photo + rng.normal(0.0, noise, photo.shape), 0, 255).astype(np.uint8)
        for _ in range(count)
    ]


def write_video(path: Path, frames: list[np.ndarray], fps: float = FPS) -> Path:
    """RGB frames -> an mp4 (MPEG-4 part 2, OpenCV's built-in encoder)."""
    import cv2

    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def turning_frames(
    pipeline, photo: np.ndarray, count: int, turn_deg: float, background: int = 150
) -> list[np.ndarray]:
    """Our hand as the pipeline fits it to `photo`, with its texture, rendered over a grey
    background turning about its wrist -> middle-MCP axis from 0 to `turn_deg` degrees."""
    from handtex.hand_layer import axis_angle_to_matrix
    from handtex.runtime.pipeline import HandTexture

    rec = pipeline.reconstruct_hands(photo, "right", None, "one").hands[0]
    verts, joints = rec.vertices, rec.joints
    axis = joints[9] - joints[0]
    axis /= np.linalg.norm(axis)
    centre = verts.mean(0)
    h, w = photo.shape[:2]
    _, _, k = pipeline.full_camera((w, h))
    frames = []
    saved = pipeline.overlay_alpha
    pipeline.overlay_alpha = 1.0  # an opaque render, not a blend
    try:
        for i in range(count):
            angle = np.radians(turn_deg) * i / max(count - 1, 1)
            r = axis_angle_to_matrix(axis * angle)
            turned = (verts - centre) @ r.T + centre
            canvas = np.full((h, w, 3), background, np.uint8)
            view = pipeline.render_view(canvas, turned, rec.faces, k, (w, h))
            shade = pipeline.pixel_shade(view, turned, rec.faces)
            drawn = HandTexture(rec.texture, 0, pipeline.pixel_uv(view, rec.faces_uv), shade)
            pipeline.draw_overlay(canvas, view, drawn)
            frames.append(canvas)
    finally:
        pipeline.overlay_alpha = saved
    return frames


# -- measurements -----------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--photos",
        type=Path,
        default=PHOTOS,
        help="realhands-dev folder (its INDEX.json's unlabelled photos)",
    )
    parser.add_argument("--workers", default="1,2", help="comma list of worker counts")
    parser.add_argument("--frames", type=int, default=60, help="frames per clip")
    parser.add_argument("--noise", type=float, default=3.0, help="still clip noise, levels")
    parser.add_argument("--turn", type=float, default=150.0, help="turning clip, degrees")
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads (clips)")
    parser.add_argument("--skip-folder", action="store_true", help="only the clips")


def folder_run(photos: Path, workers: int, tmp: Path) -> dict:
    """Measurement 1 for one worker count."""
    index = json.loads((photos / "INDEX.json").read_text())["entries"]
    folder = tmp / "photos"
    if not folder.exists():
        for entry in index:
            if entry["keypoints_2d"] is None:
                link = folder / entry["image"]
                link.parent.mkdir(parents=True, exist_ok=True)
                link.symlink_to(photos / entry["image"])
        (folder / "corrupt.jpg").write_bytes(PHOTO.read_bytes()[:2000])  # truncated JPEG
    out = tmp / f"out_w{workers}"
    command = [
        sys.executable,
        "-m",
        "service.batch",
        str(folder),
        "--out",
        str(out),
        "--hands",
        "all",
        "--workers",
        str(workers),
        "--no-progress",
    ]
    start = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    summary = json.loads((out / "summary.json").read_text())
    images = summary["done"] + summary["no_hand"]
    return {
        "workers": workers,
        "exit_status": proc.returncode,
        "command": f"python -m service.batch PHOTOS --out OUT --hands all --workers {workers}",
        "images": images,
        "hands": summary["hands"],
        "failed": summary["failed"],
        "failures": summary["failures"],
        "wall_s_command": round(wall, 2),
        "wall_s_processing": summary["wall_s"],
        "images_per_s_command": round(images / wall, 3),
        "images_per_s_processing": summary["items_per_s"],
        "image_ms_p50": summary["image_ms_p50"],
        "image_ms_p90": summary["image_ms_p90"],
        "outputs": sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()),
    }


def clip_run(pipeline, path: Path, tmp: Path, **settings) -> tuple[dict, list[dict]]:
    """A clip through `process_video`; its report and its JSON lines."""
    from service.batch.video import VideoSettings, process_video

    out = tmp / f"clip_{len(list(tmp.iterdir()))}"
    record = process_video(
        path, "clip", out, pipeline, "auto", "one", ("json",), VideoSettings(**settings)
    )
    report = json.loads((out / "clip.json").read_text())
    lines = [json.loads(x) for x in (out / "clip.jsonl").read_text().splitlines()]
    report["wall_ms"] = record.ms
    return report, lines


def keypoint_series(lines: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 21, 2) mesh keypoints and (N,) box sides of track 0 over the frames it is in."""
    kps, sides = [], []
    for line in lines:
        hand = next((h for h in line["hands"] if h["track_id"] == 0), None)
        if hand is not None:
            kps.append(hand["keypoints_2d"])
            x1, y1, x2, y2 = hand["bbox"]
            sides.append(max(x2 - x1, y2 - y1))
    return np.asarray(kps, np.float64), np.asarray(sides, np.float64)


def jitter(lines: list[dict]) -> dict:
    """Mean frame-to-frame motion of the mesh's 21 keypoints (pixels, and per box side)."""
    kps, sides = keypoint_series(lines)
    step = np.linalg.norm(np.diff(kps, axis=0), axis=-1).mean(-1)
    return {
        "frames": len(kps),
        "jitter_px": round(float(step.mean()), 3),
        "jitter_per_box": round(float((step / sides[1:]).mean()), 5),
    }


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from PIL import Image

    from service.batch.runner import BatchConfig, Worker

    results: dict = {
        "what": __doc__.strip().splitlines()[0],
        "cpu_count": os.cpu_count(),
        "loadavg_1_5_15": [round(x, 2) for x in os.getloadavg()],
    }
    with tempfile.TemporaryDirectory(prefix="handtex-bench-batch-") as tmp_name:
        tmp = Path(tmp_name)
        if not args.skip_folder and (args.photos / "INDEX.json").is_file():
            results["folder"] = [
                folder_run(args.photos, int(w), tmp) for w in args.workers.split(",")
            ]
            log.info(
                "folder: %s", [(r["workers"], r["images_per_s_command"]) for r in results["folder"]]
            )
        pipeline = Worker(BatchConfig(out=tmp, threads=args.threads)).pipeline
        photo = np.asarray(Image.open(PHOTO).convert("RGB"))
        clips = tmp / "clips"
        clips.mkdir()
        runs = tmp / "runs"
        runs.mkdir()
        moving = write_video(clips / "moving.mp4", moving_frames(photo, args.frames))
        still = write_video(clips / "still.mp4", still_frames(photo, args.frames, args.noise))
        speed = {}
        modes = (
            ("tracking", True, 4),
            ("tracking, completer every frame", True, 1),
            ("detect_every_frame", False, 4),
        )
        for name, track, every in modes:
            report, lines = clip_run(
                pipeline, moving, runs, track=track, smooth=False, complete_every=every
            )
            speed[name] = {
                k: report[k]
                for k in ("frames", "frames_per_s", "frame_ms_p50", "frame_ms_p90", "tracker")
            }
            # The front end alone (detector and/or landmark crops), without fit and texture.
            hands_ms = [ln["timings_ms"].get("tracking", 0.0) for ln in lines]
            speed[name]["frontend_ms_mean"] = round(float(np.mean(hands_ms)), 2)
        results["speed"] = speed
        log.info("speed: %s", {k: v["frames_per_s"] for k, v in speed.items()})
        results["jitter_still"] = {}
        stills = {"hand.jpg": still}
        real = args.photos / REAL_STILL
        if real.is_file():  # a real photo too, read in place
            real_photo = np.asarray(Image.open(real).convert("RGB"))
            stills[REAL_STILL] = write_video(
                clips / "still_real.mp4", still_frames(real_photo, args.frames, args.noise)
            )
        for clip_name, clip in stills.items():
            for name, smooth in (("smoothed", True), ("raw", False)):
                _, lines = clip_run(pipeline, clip, runs, smooth=smooth)
                results["jitter_still"][f"{clip_name}, {name}"] = jitter(lines)
        _, smooth_lines = clip_run(pipeline, moving, runs, smooth=True)
        _, raw_lines = clip_run(pipeline, moving, runs, smooth=False)
        a, sides = keypoint_series(smooth_lines)
        b, _ = keypoint_series(raw_lines)
        n = min(len(a), len(b))
        gap = np.linalg.norm(a[:n] - b[:n], axis=-1).mean(-1)
        results["moving_smoothed_vs_raw"] = {
            "frames": n,
            "mean_px": round(float(gap.mean()), 3),
            "mean_per_box": round(float((gap / sides[:n]).mean()), 5),
            "jitter_smoothed": jitter(smooth_lines),
            "jitter_raw": jitter(raw_lines),
        }
        log.info("jitter: %s", results["jitter_still"])
        turning = write_video(
            clips / "turning.mp4", turning_frames(pipeline, photo, args.frames, args.turn)
        )
        report, lines = clip_run(pipeline, turning, runs, smooth=True)
        coverage = [
            [line["frame"], hand["track_id"], hand["texture_coverage"]]
            for line in lines
            for hand in line["hands"][:1]
        ]
        single, _ = clip_run(
            pipeline, write_video(clips / "one.mp4", turning_frames(pipeline, photo, 1, 0.0)), runs
        )
        results["texture_fill"] = {
            "turn_deg": args.turn,
            "frames": len(lines),
            "tracks": report["tracks"],
            "per_frame": coverage,
            "one_frame_coverage": single["tracks"][0]["texture_coverage"]
            if single["tracks"]
            else None,
        }
    results["loadavg_1_5_15_end"] = [round(x, 2) for x in os.getloadavg()]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "batch.json").write_text(json.dumps(results, indent=1))
    (RESULTS / "batch.md").write_text(markdown(results))
    log.info("wrote %s", RESULTS / "batch.md")
    return 0


def markdown(r: dict) -> str:
    """The results as the tables of batch.md."""
    out = [
        "# python -m bench batch",
        "",
        r["what"],
        "",
        f"CPU: {r['cpu_count']} cores, load average {r['loadavg_1_5_15']} at the start and "
        f"{r.get('loadavg_1_5_15_end')} at the end (a shared machine: timings are noisy; "
        "with more runnable processes than cores, more workers only compete).",
        "",
    ]
    if "folder" in r:
        out += [
            "## Folder of real photos (`python -m service.batch DIR --out OUT --hands all "
            "--workers N`)",
            "",
            "| workers | images | hands | failed | images/s (command) | images/s "
            "(processing) | p50 ms | p90 ms |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for f in r["folder"]:
            out.append(
                f"| {f['workers']} | {f['images']} | {f['hands']} | {f['failed']} | "
                f"{f['images_per_s_command']} | {f['images_per_s_processing']} | "
                f"{f['image_ms_p50']} | {f['image_ms_p90']} |"
            )
        first = r["folder"][0]["outputs"]
        example = [o for o in first if o.startswith("hamer_example_images/test1")]
        out += [
            "",
            f"Outputs: {len(first)} files, e.g. for hamer_example_images/test1.jpg: "
            + ", ".join(f"`{o}`" for o in example)
            + ".",
        ]
        fails = r["folder"][0]["failures"]
        out += [
            "",
            "Reported and skipped: "
            + "; ".join(f"`{Path(x['path']).name}`: {x['reason']}" for x in fails),
            "",
        ]
    s = r["speed"]
    out += [
        "## Video speed (moving clip)",
        "",
        "| mode | frames | frames/s | p50 ms | p90 ms | front end ms (mean) | detector calls "
        "| tracking crops |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, v in s.items():
        t = v["tracker"]
        out.append(
            f"| {name} | {v['frames']} | {v['frames_per_s']} | {v['frame_ms_p50']} | "
            f"{v['frame_ms_p90']} | {v['frontend_ms_mean']} | {t['detector_calls']} | "
            f"{t['tracking_crops']} |"
        )
    j = r["jitter_still"]
    m = r["moving_smoothed_vs_raw"]
    out += [
        "",
        "## Jitter (still hand, noisy frames)",
        "",
        "| clip, filter | frames | jitter px | jitter / box side |",
        "|---|---|---|---|",
    ]
    for name, v in j.items():
        out.append(f"| {name} | {v['frames']} | {v['jitter_px']} | {v['jitter_per_box']} |")
    out += [
        "",
        f"Moving clip: smoothed keypoints are {m['mean_px']} px "
        f"({m['mean_per_box']} box sides) from the raw ones on average (the lag).",
        "",
    ]
    t = r["texture_fill"]
    cov = t["per_frame"]
    marks = sorted({0, len(cov) // 4, len(cov) // 2, 3 * len(cov) // 4, len(cov) - 1})
    out += [
        f"## Texture fill (hand turning {t['turn_deg']:g} degrees)",
        "",
        f"One frame alone covers {t['one_frame_coverage']} of the UV layout; the track's "
        f"accumulated texture, frame by frame ({len(cov)} of {t['frames']} frames with the "
        "hand found):",
        "",
        "| frame | track | coverage so far |",
        "|---|---|---|",
    ]
    for i in marks:
        if cov:
            frame, track, value = cov[i]
            out.append(f"| {frame} | {track} | {value} |")
    out.append("")
    return "\n".join(out)
