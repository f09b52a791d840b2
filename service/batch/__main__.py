"""python -m service.batch INPUT --out DIR: reconstruct the hands in photos, folders and videos.

INPUT is an image (JPEG/PNG/WebP), a folder (walked recursively for images and videos), a
video OpenCV can read (.mp4, .avi, .mov, .mkv, .webm, ...), or a shard list (.txt/.lst, one
input path per line). The pipeline is the service's (`/reconstruct`), with the same models
and HANDTEX_* settings, and no server.

Per image, in DIR (the input's relative path without suffix as NAME):
  NAME.json                 what /reconstruct answers (texture_png/overlay_png null unless
                            --embed-images; with --hands one and no hand: {"detail": ...})
  NAME_hand{i}.glb          textured glTF binary of hand i
  NAME_hand{i}.obj/.mtl     Wavefront OBJ + material, with NAME_hand{i}_texture.png
  NAME_hand{i}_albedo.png   with --format ...,albedo: the texture, the fitted lighting
                            divided out (NAME.json's `lighting`)
  NAME_overlay.png          the photo with every hand drawn on it
Per video: NAME.jsonl (one JSON line per frame, hands by track id), NAME_track{id}.glb/.obj
and _texture.png (the track's last mesh, texture accumulated over its frames),
NAME_overlay.mp4 with --video-out, NAME.json (frames, tracks, coverage, speed).
DIR/summary.json (summary-I-of-N.json for --shard I/N): counts, failures with reasons,
p50/p90 ms per image. Files that cannot be read are reported there and skipped; a rerun
skips items whose NAME.json exists (--overwrite redoes them).

Exit status: 0 when every item was processed, 1 when some failed (see the summary),
2 for a usage error (bad option, no input).

Many machines: run one process per shard, e.g. a SLURM array
  sbatch --array=0-15 --wrap 'python -m service.batch IN --out OUT \\
      --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT'
then `python -m service.batch.merge OUT` (docs/batch.md).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from service.batch.inputs import InputError, discover, parse_shard, shard
from service.batch.runner import BatchConfig, default_threads, run_items
from service.batch.smoothing import EuroSettings, SmoothingSettings
from service.batch.summary import log_summary, summarise, summary_path
from service.batch.video import VideoSettings
from service.batch.writers import FORMATS, parse_formats, write_atomic

log = logging.getLogger("service.batch")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m service.batch",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("input", type=Path, metavar="INPUT", help="image, folder, video or shard list")
    p.add_argument("--out", type=Path, required=True, help="output folder (created)")
    p.add_argument(
        "--hands",
        choices=("one", "all"),
        default="one",
        help="one: the most confident hand per image; all: every hand (default one)",
    )
    p.add_argument(
        "--side",
        choices=("auto", "right", "left"),
        default="auto",
        help="auto: the landmark network's handedness; right/left: impose it",
    )
    p.add_argument(
        "--format",
        default="all",
        metavar="LIST",
        help=f"comma list of {','.join(FORMATS)} or all (default all)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="worker processes, each with its own models (default 1)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="onnxruntime threads per model and worker (default: cores / workers)",
    )
    p.add_argument(
        "--shard",
        default=None,
        metavar="I/N",
        help="process only shard I of N of the sorted inputs (items I, I+N, ...)",
    )
    p.add_argument("--overwrite", action="store_true", help="redo items already done")
    p.add_argument(
        "--embed-images",
        action="store_true",
        help="also put the texture and overlay PNGs in NAME.json as base64, as "
        "/reconstruct does by default",
    )
    p.add_argument(
        "--model-dir",
        type=Path,
        default=None,
        help="folder with the ONNX models (default HANDTEX_MODEL_DIR or models/)",
    )
    p.add_argument(
        "--frontend-dir",
        type=Path,
        default=None,
        help="folder with the MediaPipe ONNX models (default models/mediapipe)",
    )
    v = p.add_argument_group("video")
    v.add_argument("--video-out", action="store_true", help="write NAME_overlay.mp4")
    v.add_argument(
        "--detect-every",
        type=int,
        default=30,
        metavar="K",
        help="run the palm detector at least every K frames while fewer than "
        "--max-hands are tracked (and whenever a track is lost; default 30)",
    )
    v.add_argument(
        "--no-track",
        action="store_true",
        help="run the detector on every frame instead of tracking (slower)",
    )
    v.add_argument(
        "--max-hands",
        type=int,
        default=None,
        help="hands tracked at once (default 1 with --hands one, 2 with all)",
    )
    v.add_argument(
        "--no-smooth",
        action="store_true",
        help="no temporal smoothing of keypoints and mesh parameters",
    )
    v.add_argument(
        "--min-cutoff",
        type=float,
        default=EuroSettings.min_cutoff,
        help="One Euro min cutoff (Hz) for keypoints and mesh: lower is "
        "steadier when still (default %(default)s)",
    )
    v.add_argument(
        "--beta",
        type=float,
        default=EuroSettings.beta,
        help="One Euro speed coefficient for keypoints and mesh: higher "
        "lags less when moving (default %(default)s)",
    )
    v.add_argument(
        "--complete-every",
        type=int,
        default=4,
        metavar="N",
        help="run the texture completer every N frames of a hand (the texels the "
        "video shows are kept every frame; only the guess for unseen ones is "
        "reused; default 4: 1.4x the frames/s on 2 cores)",
    )
    v.add_argument("--max-frames", type=int, default=0, help="stop after N frames (0: all)")
    p.add_argument(
        "--log-level",
        default="info",
        choices=("debug", "info", "warning", "error"),
        help="default info",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def config_from(args: argparse.Namespace) -> BatchConfig:
    """The worker configuration the command line asks for.

    Raises:
        ValueError: an option out of range (the message names it).
    """
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.threads is not None and args.threads < 1:
        raise ValueError(f"--threads must be at least 1, got {args.threads}")
    if args.max_hands is not None and args.max_hands < 1:
        raise ValueError(f"--max-hands must be at least 1, got {args.max_hands}")
    if args.detect_every < 1:
        raise ValueError(f"--detect-every must be at least 1, got {args.detect_every}")
    if args.complete_every < 1:
        raise ValueError(f"--complete-every must be at least 1, got {args.complete_every}")
    if args.min_cutoff <= 0 or args.beta < 0:
        raise ValueError("--min-cutoff must be > 0 and --beta >= 0")
    euro = EuroSettings(args.min_cutoff, args.beta)
    smoothing = SmoothingSettings(keypoints=euro, mesh=euro)
    video = VideoSettings(
        detect_every=args.detect_every,
        track=not args.no_track,
        max_hands=args.max_hands,
        smooth=not args.no_smooth,
        smoothing=smoothing,
        video_out=args.video_out,
        max_frames=max(args.max_frames, 0),
        complete_every=args.complete_every,
    )
    threads = args.threads or (default_threads(args.workers) if args.workers > 1 else None)
    return BatchConfig(
        out=args.out,
        hands=args.hands,
        side=args.side,
        formats=parse_formats(args.format),
        overwrite=args.overwrite,
        embed_images=args.embed_images,
        model_dir=args.model_dir,
        frontend_dir=args.frontend_dir,
        threads=threads,
        video=video,
        log_level=args.log_level.upper(),
    )


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    try:
        config = config_from(args)
        index, count = parse_shard(args.shard)
        items = shard(discover(args.input, exclude=args.out), index, count)
    except (ValueError, InputError) as err:
        parser.print_usage(sys.stderr)
        print(f"error: {err}", file=sys.stderr)
        return 2
    from handtex.runtime.models import ModelError

    log.info("%d item(s) (shard %d/%d) -> %s", len(items), index, count, args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        records = run_items(items, config, args.workers, progress=not args.no_progress)
    except ModelError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    summary = summarise(records, time.perf_counter() - start, (index, count))
    path = summary_path(args.out, (index, count))
    write_atomic(path, json.dumps(summary, indent=1).encode())
    log_summary(summary)
    log.info("summary: %s", path)
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
