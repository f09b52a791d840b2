"""What a batch run did, per item and in sum: counts, failures with their reasons, timings.

One `Record` per item (image or video) comes back from the worker that processed it; the
`Summary` is written as `summary.json` in the output folder (`summary-<i>-of-<n>.json` for a
shard, so shards of one run never overwrite each other's) and logged at the end.
`merge_summaries` sums the shard files of a sharded run.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

STATUSES = ("done", "no_hand", "skipped", "failed")


@dataclass
class Record:
    """One item's outcome. status: done, no_hand (hands=one found none), skipped (already
    done by an earlier run), failed (`reason` says why). ms: wall time of the item.
    frames: video frames read (0 for an image)."""

    name: str
    path: str
    status: str
    hands: int = 0
    ms: float = 0.0
    reason: str | None = None
    frames: int = 0
    outputs: list[str] = field(default_factory=list)


def percentile(values: list[float], q: float) -> float | None:
    return None if not values else round(float(np.percentile(values, q)), 1)


def summarise(records: list[Record], wall_s: float, shard: tuple[int, int] = (0, 1)) -> dict:
    """The run's summary: counts per status, hands found, failures, p50/p90 ms per processed
    image, images (and video frames) per second of wall time."""
    counts = {s: sum(r.status == s for r in records) for s in STATUSES}
    timed = [r.ms for r in records if r.status in ("done", "no_hand") and not r.frames]
    frames = sum(r.frames for r in records)
    processed = counts["done"] + counts["no_hand"]
    return {
        "items": len(records),
        **counts,
        "hands": sum(r.hands for r in records),
        "frames": frames,
        "wall_s": round(wall_s, 2),
        "items_per_s": round(processed / wall_s, 3) if wall_s > 0 else None,
        "image_ms_p50": percentile(timed, 50),
        "image_ms_p90": percentile(timed, 90),
        "shard": f"{shard[0]}/{shard[1]}",
        "failures": [{"path": r.path, "reason": r.reason} for r in records if r.status == "failed"],
        "records": [asdict(r) for r in records],
    }


def summary_path(out: Path, shard: tuple[int, int]) -> Path:
    index, count = shard
    return out / ("summary.json" if count == 1 else f"summary-{index}-of-{count}.json")


def log_summary(summary: dict) -> None:
    video = ""
    if summary["frames"]:
        video = f"; {summary['frames']} video frame(s)"
    log.info(
        "%d item(s): %d done, %d without a hand, %d skipped (done before), %d failed; "
        "%d hand(s); p50 %s ms per image%s; %.1f s wall",
        summary["items"],
        summary["done"],
        summary["no_hand"],
        summary["skipped"],
        summary["failed"],
        summary["hands"],
        summary["image_ms_p50"],
        video,
        summary["wall_s"],
    )
    for fail in summary["failures"]:
        log.warning("failed: %s: %s", fail["path"], fail["reason"])


def merge_summaries(paths: list[Path]) -> dict:
    """One summary from shard summaries (their records pooled; wall time: the slowest)."""
    parts = [json.loads(Path(p).read_text()) for p in paths]
    records = [Record(**r) for part in parts for r in part["records"]]
    merged = summarise(records, max((p["wall_s"] for p in parts), default=0.0))
    merged["shard"] = f"{len(parts)} shard(s)"
    return merged
