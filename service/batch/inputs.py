"""What a batch run reads: the input list (an image, a folder walked recursively, a video, or a
shard list file), the share of it this process takes (`--shard i/n`), and decoded images.

Order is the sorted relative path, so every process of a sharded run sees the same list and
shard i takes items i, i + n, i + 2n, ... (round-robin: a folder sorted by name often groups
large photos together, and round-robin spreads them). Images are decoded as the service
decodes uploads (`handtex.runtime.images.decode_image`: EXIF orientation, 8-bit RGB, pixel limit);
OpenCV only at the video edge (BGR frames turned to RGB there).
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
LIST_SUFFIXES = (".txt", ".lst")  # a shard list: one input path per line


class InputError(ValueError):
    """An input that cannot be processed; the message says which and why."""


@dataclass(frozen=True)
class Item:
    """One input: `path` on disk, `name` its output stem relative to the output folder
    (the relative path without suffix, made unique), and whether it is a video."""

    path: Path
    name: str
    video: bool


def kind_of(path: Path) -> str | None:
    """ "image", "video" or None, from the file name's suffix."""
    suffix = path.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return "image"
    if suffix in VIDEO_SUFFIXES:
        return "video"
    return None


def discover(source: Path, exclude: Path | None = None) -> list[Item]:
    """The items of `source`: one file, every image and video under a folder, or the paths
    listed in a .txt/.lst shard list (relative paths are relative to the list's folder).
    Files under `exclude` (the output folder, when it lies inside the input folder) are not
    inputs: a rerun must not take the last run's overlays for photos.

    Raises:
        InputError: `source` does not exist, or a folder/list holds nothing to process.
    """
    source = Path(source)
    if not source.exists():
        raise InputError(f"{source}: no such file or folder")
    if source.is_dir():
        files = sorted(p for p in source.rglob("*") if p.is_file())
        if exclude is not None:
            skip = Path(exclude).absolute()
            files = [p for p in files if skip not in p.absolute().parents]
        chosen = [p for p in files if kind_of(p) is not None]
        ignored = len(files) - len(chosen)
        if ignored:
            log.info(
                "%s: %d file(s) ignored (not %s)",
                source,
                ignored,
                "/".join(s.lstrip(".") for s in IMAGE_SUFFIXES + VIDEO_SUFFIXES),
            )
        if not chosen:
            raise InputError(
                f"{source}: no image ({', '.join(IMAGE_SUFFIXES)}) or video "
                f"({', '.join(VIDEO_SUFFIXES)}) under this folder"
            )
        return _named(chosen, source)
    if source.suffix.lower() in LIST_SUFFIXES:
        lines = [ln.strip() for ln in source.read_text().splitlines()]
        paths = [Path(ln) for ln in lines if ln and not ln.startswith("#")]
        paths = [p if p.is_absolute() else source.parent / p for p in paths]
        if not paths:
            raise InputError(f"{source}: the list names no input (one path per line)")
        return _named(paths, _common_root(paths))
    # A single file of any suffix: an image unless it says video (decoding says the rest).
    return [Item(source, source.stem, kind_of(source) == "video")]


def _common_root(paths: list[Path]) -> Path:
    """The deepest folder holding every path (absolute, symbolic links not followed)."""
    return Path(os.path.commonpath([str(p.absolute().parent) for p in paths]))


def _named(paths: list[Path], root: Path) -> list[Item]:
    """Items named by their path under `root` without suffix (links not followed, so a
    folder of links to photos names them by the links); a name two files would share
    (photo.jpg and photo.png) keeps its suffix as `photo_png`, and then a counter."""
    rels = [Path(os.path.relpath(p.absolute(), root.absolute())) for p in paths]
    stems = [rel.with_suffix("").as_posix() for rel in rels]
    count = Counter(stems)
    names = [
        s if count[s] == 1 else f"{s}_{r.suffix.lstrip('.').lower()}"
        for s, r in zip(stems, rels, strict=True)
    ]
    count, seen = Counter(names), Counter()
    for i, name in enumerate(names):
        if count[name] > 1:
            seen[name] += 1
            names[i] = f"{name}_{seen[name]}"
    items = [Item(Path(p), n, kind_of(p) == "video") for p, n in zip(paths, names, strict=True)]
    return sorted(items, key=lambda it: it.name)


def parse_shard(text: str | None) -> tuple[int, int]:
    """ "i/n" -> (i, n) with 0 <= i < n; None -> (0, 1), the whole list.

    Raises:
        InputError: not two integers i/n with 0 <= i < n.
    """
    if text is None:
        return 0, 1
    try:
        index, count = (int(v) for v in text.split("/"))
    except ValueError:
        index, count = -1, 0
    if count < 1 or not 0 <= index < count:
        raise InputError(
            f"--shard {text!r}: expected i/n with 0 <= i < n, e.g. 0/4 "
            "(under a SLURM array: $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT)"
        )
    return index, count


def shard(items: list[Item], index: int, count: int) -> list[Item]:
    """Shard `index` of `count`: items index, index + count, ... of the sorted list."""
    return items[index::count]


def read_image(path: Path, max_pixels: int):
    """(H, W, 3) uint8 RGB of an image file, decoded as the service decodes uploads.

    Raises:
        InputError: unreadable file, unsupported format, corrupt data, too many pixels.
    """
    from handtex.runtime.errors import BadInput
    from handtex.runtime.images import decode_image

    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read the file ({err.strerror or err})") from err
    try:
        return decode_image(data, max_pixels)
    except BadInput as err:
        raise InputError(err.reason) from err
