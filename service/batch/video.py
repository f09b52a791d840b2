"""One video through the pipeline: hands tracked, smoothed, textured over frames; per-frame
JSON lines, an overlay video, and each track's final mesh and accumulated texture.

Files, for a video named `NAME` (see `writers` for the mesh files):

- `NAME.jsonl`: one line per frame, `{"frame", "time_s", "detector", "hands": [...],
  "timings_ms"}`; each hand has `track_id`, `side`, `bbox`, `presence`, `handedness_score`,
  `keypoints_2d` (the mesh's), `landmarks_2d` (smoothed, what was fitted), `joints_3d`,
  `camera`, `mano`, `fit` and `texture_coverage` (share of the UV layout seen so far) — the
  /reconstruct hand's keys without the mesh arrays (pose them from `mano` with the asset).
- `NAME_track{id}.glb/.obj/.mtl`, `NAME_track{id}_texture.png`: each track's mesh at its last
  frame with the texture accumulated over all its frames.
- `NAME_overlay.mp4` (`--video-out`): every frame with its hands drawn (render scale).
- `NAME.json` (the marker, last): frames, fps, the tracker's counts, per track its frames
  and final coverage, and the frames per second processed.

Time stamps are frame index / the container's fps (30 when it does not say), which is what
the filters' cutoffs in Hz are measured against.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handtex.runtime.pipeline import (
    HandsResult,
    Pipeline,
    Reconstruction,
    StageTimer,
    hand_side,
    size_of,
)
from service.batch.inputs import InputError
from service.batch.progress import Progress
from service.batch.smoothing import HandSmoother, SmoothingSettings
from service.batch.summary import Record, percentile
from service.batch.texture_memory import MAX_FRAMES, EveryNthCompletion, TextureMemory
from service.batch.tracking import HandTracker, Track
from service.batch.writers import marker_path, write_atomic, write_hand

log = logging.getLogger(__name__)

DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class VideoSettings:
    """How a video is processed.

    detect_every: frames between detector runs while fewer than max_hands are tracked.
    track: follow hands from frame to frame (False: the detector on every frame).
    max_hands: hands tracked at once (None: 1 for hands=one, 2 for hands=all).
    smooth: One Euro filters on keypoints and mesh parameters (`smoothing`).
    video_out: write the overlay video. max_frames: stop after this many (0: all).
    texture_frames: a texel's running colour averages at most this many frames.
    complete_every: run the texture completer every this many frames of a track
        (`texture_memory.EveryNthCompletion`); 1: every frame.
    """

    detect_every: int = 30
    track: bool = True
    max_hands: int | None = None
    smooth: bool = True
    smoothing: SmoothingSettings = SmoothingSettings()
    video_out: bool = False
    max_frames: int = 0
    texture_frames: int = MAX_FRAMES
    complete_every: int = 4


def open_video(path: Path):
    """An opened cv2.VideoCapture, its fps and frame count (0 when the container is silent).

    Raises:
        InputError: OpenCV cannot open the file as a video.
    """
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise InputError(
            "OpenCV cannot open it as a video (unknown container or codec, or "
            "not a video); convert it, e.g. ffmpeg -i IN -c:v libx264 OUT.mp4"
        )
    fps = cap.get(cv2.CAP_PROP_FPS)
    fps = fps if math.isfinite(fps) and fps > 0 else DEFAULT_FPS
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    return cap, float(fps), max(count, 0)


def _r(a, decimals: int) -> list:
    return np.round(np.asarray(a, np.float64), decimals).tolist()


def frame_hand(track: Track, rec: Reconstruction) -> dict:
    """One hand of a frame line (module docstring)."""
    hand = rec.hand
    return {
        "track_id": track.id,
        "side": rec.side,
        "bbox": _r(rec.bbox, 3),
        "presence": round(float(hand.presence), 6),
        "handedness_score": round(float(hand.side_score(rec.side)), 6),
        "keypoints_2d": _r(rec.keypoints_2d, 3),
        "landmarks_2d": _r(hand.keypoints, 3),
        "joints_3d": _r(rec.joints, 6),
        "camera": {
            "focal_length": _r(rec.focal_length, 3),
            "principal_point": _r(rec.principal_point, 3),
            "translation": _r(rec.translation, 6),
        },
        "mano": {
            "global_orient": _r(np.reshape(rec.global_orient, -1), 6),
            "hand_pose": _r(np.reshape(rec.hand_pose, -1), 6),
            "betas": _r(np.reshape(rec.betas, -1), 6),
        },
        "fit": None
        if rec.fit is None
        else {
            "residual_px_before": round(float(rec.fit.residual_px_before), 3),
            "residual_px_after": round(float(rec.fit.residual_px_after), 3),
            "iterations": int(rec.fit.iterations),
        },
        "texture_coverage": None if track.memory is None else round(track.memory.coverage(), 5),
        "texture_samples": int(rec.texture_samples),
    }


class VideoWriter:
    """The overlay video, opened at the first frame's size (frames are RGB, OpenCV's BGR
    only here)."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps, self._writer = path, fps, None

    def write(self, rgb: np.ndarray) -> None:
        import cv2

        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = rgb.shape[:2]
            self._writer = cv2.VideoWriter(
                str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h)
            )
            if not self._writer.isOpened():
                raise InputError(f"OpenCV cannot write {self.path} (no mp4v encoder?)")
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()


def make_tracker(pipeline: Pipeline, side: str, hands: str, settings: VideoSettings) -> HandTracker:
    """A tracker whose tracks carry a texture memory and (with `smooth`) a smoother."""
    models = pipeline.models
    max_hands = settings.max_hands or (1 if hands == "one" else 2)

    def memory() -> TextureMemory:
        return TextureMemory(models.texture_size, pipeline.uv_mask, settings.texture_frames)

    def smoother() -> HandSmoother:
        return HandSmoother(models.asset, pipeline.fitter.prior, settings.smoothing)

    return HandTracker(
        pipeline.frontend,
        max_hands,
        settings.detect_every,
        None if side == "auto" else side,
        memory=memory,
        smoother=smoother if settings.smooth else None,
        track=settings.track,
    )


def process_video(
    path: Path,
    name: str,
    out: Path,
    pipeline: Pipeline,
    side: str,
    hands: str,
    formats: tuple[str, ...],
    settings: VideoSettings,
    progress: bool = False,
) -> Record:
    """Every frame of the video at `path` (module docstring); returns its record.

    Raises:
        InputError: the file is not a readable video, or has no decodable frame.
    """
    import cv2

    start = time.perf_counter()
    cap, fps, count = open_video(path)
    if settings.max_frames:
        count = min(count, settings.max_frames) if count else settings.max_frames
    tracker = make_tracker(pipeline, side, hands, settings)
    writer = VideoWriter(out / f"{name}_overlay.mp4", fps) if settings.video_out else None
    lines_path = out / f"{name}.jsonl"
    lines_path.parent.mkdir(parents=True, exist_ok=True)
    tmp_lines = lines_path.with_name(f".{lines_path.name}.tmp")
    last: dict[int, Reconstruction] = {}
    completions: dict[int, EveryNthCompletion] = {}
    frame_ms: list[float] = []
    frame = 0
    try:
        with open(tmp_lines, "w") as lines, Progress(count or None, name, "frame", progress) as bar:
            while not settings.max_frames or frame < settings.max_frames:
                ok, bgr = cap.read()
                if not ok:
                    break
                tick = time.perf_counter()
                rgb = np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
                line, recs = process_frame(
                    pipeline,
                    tracker,
                    rgb,
                    frame,
                    frame / fps,
                    side,
                    writer,
                    completions,
                    settings.complete_every,
                )
                last.update(recs)
                lines.write(json.dumps(line, allow_nan=False) + "\n")
                frame_ms.append(1000.0 * (time.perf_counter() - tick))
                frame += 1
                bar.update(1, f"{len(recs)} hand(s)")
    except BaseException:
        tmp_lines.unlink(missing_ok=True)  # no half-written lines left behind
        raise
    finally:
        cap.release()
        if writer is not None:
            writer.close()
    if frame == 0:
        tmp_lines.unlink(missing_ok=True)
        raise InputError("no frame could be decoded from the video")
    tmp_lines.replace(lines_path)
    outputs = [lines_path] + ([writer.path] if writer is not None else [])
    for track_id, rec in sorted(last.items()):
        outputs += write_hand(out, f"{name}_track{track_id}", rec, formats)
    wall = time.perf_counter() - start
    stats = tracker.stats
    tracks = [
        {
            "track_id": tr.id,
            "side": tr.smoothed.side,
            "first_frame": tr.first,
            "last_frame": tr.last,
            "frames": tr.frames,
            "texture_coverage": None if tr.memory is None else round(tr.memory.coverage(), 5),
        }
        for tr in tracker.tracks
    ]
    report = {
        "video": str(path),
        "frames": frame,
        "fps": fps,
        "tracks": tracks,
        "tracker": vars(stats),
        "frames_per_s": round(frame / wall, 3),
        "frame_ms_p50": percentile(frame_ms, 50),
        "frame_ms_p90": percentile(frame_ms, 90),
        "settings": {
            "detect_every": settings.detect_every,
            "track": settings.track,
            "smooth": settings.smooth,
            "max_hands": tracker.max_hands,
            "complete_every": settings.complete_every,
        },
    }
    marker = marker_path(out, name, formats)
    write_atomic(marker, json.dumps(report, indent=1).encode() if "json" in formats else b"")
    return Record(
        name,
        str(path),
        "done",
        hands=len(tracker.tracks),
        ms=1000.0 * wall,
        frames=frame,
        outputs=[str(p) for p in [*outputs, marker]],
    )


def reconstruct_tracks(
    pipeline: Pipeline,
    rgb: np.ndarray,
    tracks: list[Track],
    tracker: HandTracker,
    t: float,
    side: str,
    completions: dict[int, EveryNthCompletion],
    complete_every: int,
    writer: VideoWriter | None,
    timer: StageTimer,
) -> HandsResult:
    """The core's steps for the tracked hands of one frame, each with its track's state: the
    fit starts from the track's last one and is smoothed over time, and the texture is
    completed from (and kept in) the track's texel memory, by its own completer calls."""
    size = size_of(rgb)
    _, _, k = pipeline.full_camera(size)
    small = pipeline.timed_downscale(rgb, timer) if tracks else None
    recs = []
    for tr in tracks:
        own = StageTimer()
        hand = tr.smoothed
        hand_side_ = hand_side(hand, side)
        if pipeline.mesh == "fit":
            fitted = pipeline.fit_hand(hand, hand_side_, size, tracker.warm_start(tr), own)
            if tr.smoother is not None:
                with own.stage("fit"):
                    fitted = tr.smoother.smooth_fit(fitted, t, k)
            rec = pipeline.fitted_hand(fitted, hand, hand_side_, size)
        else:
            rec = pipeline.place_hand(rgb, hand, hand_side_, None, own)
        if tr.id not in completions:
            completions[tr.id] = EveryNthCompletion(pipeline.complete, complete_every)
        view = pipeline.render(small, rec, own)
        textured = pipeline.texture_hand(
            view, rec, own, writer is not None, tr.memory, completions[tr.id]
        )
        pipeline.add_texture(rec, view, textured)
        rec.timings_ms = own.total()
        timer.merge(own)
        recs.append(rec)
    result = HandsResult(size, recs)
    if writer is not None:
        with timer.stage("overlay"):
            canvas = (small if small is not None else pipeline.downscale(rgb)).copy()
            result.overlay = pipeline.composite(canvas, recs)
    return result


def process_frame(
    pipeline: Pipeline,
    tracker: HandTracker,
    rgb: np.ndarray,
    frame: int,
    t: float,
    side: str,
    writer: VideoWriter | None = None,
    completions: dict[int, EveryNthCompletion] | None = None,
    complete_every: int = 1,
) -> tuple[dict, dict[int, Reconstruction]]:
    """One frame: track, fit (warm-started, smoothed), texture into each track's memory,
    overlay; returns its JSON line and the reconstruction per track id. `completions`: the
    tracks' completer calls (kept across frames by the caller), made on first use."""
    completions = {} if completions is None else completions
    timer = StageTimer()
    calls = tracker.stats.detector_calls
    with timer.stage("tracking"):
        tracks = tracker.step(rgb, frame, t)
    result = reconstruct_tracks(
        pipeline, rgb, tracks, tracker, t, side, completions, complete_every, writer, timer
    )
    recs = {}
    for tr, rec in zip(tracks, result.hands, strict=True):
        fit = rec.fit
        tracker.remember_fit(
            tr,
            None if fit is None else fit.params,
            rec.side,
            np.inf if fit is None else fit.residual_box_after,
        )
        recs[tr.id] = rec
    if writer is not None and result.overlay is not None:
        with timer.stage("video_out"):
            writer.write(result.overlay)
    line = {
        "frame": frame,
        "time_s": round(t, 4),
        "detector": tracker.stats.detector_calls > calls,
        "hands": [frame_hand(tr, recs[tr.id]) for tr in tracks],
        "timings_ms": timer.total(),
    }
    return line, recs
