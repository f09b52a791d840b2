"""A folder of real photos for measuring: `INDEX.json` + the photos it names, in the format
of `../shared/realhands-dev` (its README).

Each entry has `image` (a path relative to the folder), `keypoints_2d` (21 x [x, y, conf]) or
null, `bbox` [x1, y1, x2, y2] or null, `side`, and optionally `source_dir`. The photos are
research-licensed: they are read where they are and never copied. Read by the benchmarks
(`python -m bench real`), the keypoint regressor's evaluation and measurements
(`training.keypoints`), never by `make test`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def load_index(root: Path) -> list[dict]:
    """The entries of `root/INDEX.json`, each with `path` resolved.

    Raises:
        FileNotFoundError: `root` has no INDEX.json (the message says what `root` must be).
    """
    index = Path(root) / "INDEX.json"
    if not index.is_file():
        raise FileNotFoundError(
            f"{index} not found: --root must be a folder in the format of "
            "../shared/realhands-dev (INDEX.json + photos)"
        )
    entries = json.loads(index.read_text())["entries"]
    for e in entries:
        e["path"] = Path(root) / e["image"]
    return entries


def annotated(entries: list[dict]) -> list[dict]:
    """The entries with both keypoints and a box."""
    return [e for e in entries if e["keypoints_2d"] is not None and e["bbox"]]


def read_photo(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB, EXIF orientation applied (as `handtex.runtime.images` does)."""
    from PIL import Image, ImageOps

    with Image.open(path) as img:
        return np.asarray(ImageOps.exif_transpose(img).convert("RGB"))


def source_of(entry: dict) -> str:
    """The entry's source folder (its `source_dir`, else its path's first part)."""
    return entry.get("source_dir") or entry["image"].split("/")[0]
