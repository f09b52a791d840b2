"""HaMeR's training shards (webdataset `.tar`) read with the stdlib, yielding `HandSample`s.

A shard is a tar whose members are `<key>.<ext>`; consecutive members with the same
key form one sample (webdataset's rule: the key is the path up to the first dot of
the file name). A HaMeR sample is one image, `<key>.jpg` (also `.jpeg`/`.png`), and
`<key>.data.pyd`, a pickled *list* of dicts, one per annotated hand in that image
(HaMeR's `split_data` iterates over it; a bare dict is accepted as one hand).
`.pyd` files are opened only with `handtex.assets.safe_pickle.SafeUnpickler`: a
pickle naming any global outside numpy arrays/scalars is refused, naming the sample.

Per-hand keys (verified in HaMeR's `hamer/datasets/image_dataset.py`, which reads
them in `process_webdataset_tar_item`): `center` (2,) and `scale` (2,) with the box
(w, h) = 200 * scale pixels; `keypoints_2d` (21, 3) full-image pixels + confidence;
`keypoints_3d` (21, 4) metres + confidence; `hand_pose` (48,) axis-angle, sliced by
HaMeR as global orient `[:3]` + 45 finger values `[3:]`; `betas` (10,); `has_hand_pose`,
`has_betas`; `right`; optionally `extra_info` (fitting losses; ignored here) and a
`<key>.detection.npz` with person masks (ignored: not a hand mask).
Crop, as HaMeR's shard path computes it: side = max of the 200 * scale box grown to the
ViT's 192:256 aspect (`expand_to_aspect_ratio(scale*200, BBOX_SHAPE).max()`), *no*
extra rescale (the shards' scale already holds the padding); `rescale` and
`aspect_wh` change that. BBOX_SHAPE = [192, 256] is what `load_hamer` sets for ViT
models (seen in code that mirrors HaMeR's config, not in HaMeR's repository itself).
Augmentation (HaMeR's scale/rotation/colour jitter) is the training pipeline's job.

Assumed: `has_hand_pose`/`has_betas` default to 0 and `keypoints_3d` to zeros when
absent. `has_pose` is `has_hand_pose`; where `has_betas` is 0 the betas are zeroed and
flagged missing (HaMeR's BETAS_REG then regresses those shapes to the mean).
"""

from __future__ import annotations

import glob
import io
import itertools
import logging
import os
import pickle
import re
import sys
import tarfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from handtex.assets.safe_pickle import SafeUnpickler, UnsafePickleError, to_plain_arrays
from handtex.camera import CROP_SIZE
from training.data.crop import box_from_center_scale, crop_hand_sample, read_rgb, split_mano_pose
from training.data.sample import HandSample

log = logging.getLogger(__name__)

IMAGE_EXTENSIONS = ("jpg", "jpeg", "png")
DATA_EXTENSION = "data.pyd"
HAMER_BBOX_SHAPE = (192.0, 256.0)  # (w, h) the ViT sees; HaMeR grows shard boxes to it
REQUIRED_KEYS = ("center", "scale", "keypoints_2d", "right")
_BRACE_RANGE = re.compile(r"\{(\d+)\.\.(\d+)\}")
_BRACE_LIST = re.compile(r"\{([^{}]*,[^{}]*)\}")


class ShardFormatError(ValueError):
    """A shard sample lacks a file or a key HaMeR's format needs (the message says which)."""


def expand_braces(pattern: str) -> list[str]:
    """`shard-{000..002}.tar` -> three names (zero padding kept); `{a,b}` alternatives too."""
    m = _BRACE_RANGE.search(pattern)
    if m:
        lo, hi = m.group(1), m.group(2)
        width = len(lo) if lo.startswith("0") or len(lo) == len(hi) else 0
        step = 1 if int(hi) >= int(lo) else -1
        return [
            name
            for i in range(int(lo), int(hi) + step, step)
            for name in expand_braces(pattern[: m.start()] + f"{i:0{width}d}" + pattern[m.end() :])
        ]
    m = _BRACE_LIST.search(pattern)
    if m:
        return [
            name
            for option in m.group(1).split(",")
            for name in expand_braces(pattern[: m.start()] + option + pattern[m.end() :])
        ]
    return [pattern]


def expand_shard_urls(urls: str | Path | Sequence[str | Path]) -> list[Path]:
    """Shard paths from a path, a glob, a brace pattern, or a list of any of those.

    `~` and `$VARS` are expanded (as HaMeR does). Raises FileNotFoundError naming the
    pattern that matched nothing or the listed file that does not exist.
    """
    items = [urls] if isinstance(urls, str | Path) else list(urls)
    paths: list[Path] = []
    for item in items:
        for name in expand_braces(os.path.expanduser(os.path.expandvars(str(item)))):
            if glob.has_magic(name):
                found = sorted(glob.glob(name))
                if not found:
                    raise FileNotFoundError(f"no shard matches {name!r} (from {str(item)!r})")
                paths.extend(Path(p) for p in found)
            elif Path(name).is_file():
                paths.append(Path(name))
            else:
                raise FileNotFoundError(f"shard {name!r} does not exist (from {str(item)!r})")
    if not paths:
        raise FileNotFoundError(f"no shards given: {urls!r}")
    return paths


def _split_key(member_name: str) -> tuple[str, str]:
    """`dir/abc.data.pyd` -> (`dir/abc`, `data.pyd`): webdataset's key / extension rule."""
    head, _, base = member_name.rpartition("/")
    stem, dot, ext = base.partition(".")
    return (f"{head}/{stem}" if head else stem), (ext.lower() if dot else "")


def iter_tar_samples(path: str | Path) -> Iterator[tuple[str, dict[str, bytes]]]:
    """Stream a webdataset tar: (key, {extension: bytes}) per sample, in tar order."""
    with tarfile.open(path, mode="r|*") as tar:
        key, files = None, {}
        for member in tar:
            if not member.isfile():
                continue
            member_key, ext = _split_key(member.name)
            if member_key != key:
                if key is not None:
                    yield key, files
                key, files = member_key, {}
            handle = tar.extractfile(member)
            files[ext] = handle.read() if handle is not None else b""
        if key is not None:
            yield key, files


def loads_pyd(data: bytes, where: str) -> list[dict[str, Any]]:
    """Unpickle a `data.pyd` with the restricted unpickler -> list of per-hand dicts.

    Raises UnsafePickleError / pickle.UnpicklingError naming `where` (shard and sample).
    """
    try:
        obj = to_plain_arrays(SafeUnpickler(io.BytesIO(data)).load())
    except UnsafePickleError as err:
        raise UnsafePickleError(f"{where}: {err}") from err
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError) as err:
        raise pickle.UnpicklingError(f"{where}: unreadable pickle ({err})") from err
    hands = [obj] if isinstance(obj, dict) else obj
    if not isinstance(hands, list | tuple) or not all(isinstance(h, dict) for h in hands):
        raise ShardFormatError(f"{where}: expected a list of dicts, found {type(obj).__name__}")
    return list(hands)


def _flag(value: Any) -> bool:
    return bool(np.asarray(value, np.float64).reshape(-1)[0] > 0)


class HamerShards:
    """Iterable over the hands of HaMeR webdataset shards, lazily, shard by shard.

    Args:
        urls: shard path(s): a list, glob or brace pattern (`shard-{000000..000003}.tar`).
        rescale: factor on the crop side (1.0: HaMeR's shard crop; see the module doc).
        aspect_wh: grow the 200 * scale box to this (w, h) aspect before taking its max
            side; None keeps the box as stored.
        min_keypoints: skip hands with fewer confident 2D keypoints (HaMeR's training
            config drops those with <= 4, FILTER_NUM_KP); 0 keeps all.
        crop_size: side of the output crops.
    For a torch DataLoader wrap it in an `IterableDataset` whose `__iter__` returns
    `iter(shards)`: inside each worker it then reads every num_workers-th shard.
    """

    def __init__(
        self,
        urls: str | Path | Sequence[str | Path],
        rescale: float = 1.0,
        aspect_wh: tuple[float, float] | None = HAMER_BBOX_SHAPE,
        min_keypoints: int = 0,
        crop_size: int = CROP_SIZE,
    ) -> None:
        self.shards = expand_shard_urls(urls)
        self.rescale = rescale
        self.aspect_wh = aspect_wh
        self.min_keypoints = min_keypoints
        self.crop_size = crop_size

    def __iter__(self) -> Iterator[HandSample]:
        shards = self.shards
        worker = _torch_worker()
        if worker is not None:
            shards = shards[worker[0] :: worker[1]]
        return itertools.chain.from_iterable(self.iter_shard(p) for p in shards)

    def iter_shard(self, path: str | Path) -> Iterator[HandSample]:
        """The HandSamples of one shard, in order (several per image when it has several hands)."""
        path = Path(path)
        log.debug("reading shard %s", path)
        for key, files in iter_tar_samples(path):
            where = f"{path}: sample {key!r}"
            image_ext = next((e for e in IMAGE_EXTENSIONS if e in files), None)
            if image_ext is None or DATA_EXTENSION not in files:
                missing = DATA_EXTENSION if image_ext else "jpg (or jpeg/png)"
                raise ShardFormatError(
                    f"{where} has no {key}.{missing}; found {sorted(files) or 'nothing'}"
                )
            hands = loads_pyd(files[DATA_EXTENSION], f"{where} ({key}.{DATA_EXTENSION})")
            image = None
            for i, hand in enumerate(hands):
                name = f"{path.stem}/{key}/{i}"
                kp_conf = np.asarray(hand.get("keypoints_2d", np.zeros((0, 3))))[..., -1:]
                if self.min_keypoints and (kp_conf > 0).sum() < self.min_keypoints:
                    continue
                if image is None:
                    image = read_rgb(files[image_ext])
                yield self.hand_sample(image, hand, name, where=f"{where} hand {i}")

    def hand_sample(
        self, image: np.ndarray, hand: dict[str, Any], name: str, where: str = ""
    ) -> HandSample:
        """One `data.pyd` hand dict + its (H, W, 3) image -> HandSample."""
        missing = [k for k in REQUIRED_KEYS if k not in hand]
        if missing:
            raise ShardFormatError(
                f"{where or name}: data.pyd lacks {missing} (has {sorted(hand)})"
            )
        center, side = box_from_center_scale(
            hand["center"], hand["scale"], rescale=self.rescale, aspect_wh=self.aspect_wh
        )
        has_pose = _flag(hand.get("has_hand_pose", 0.0)) and "hand_pose" in hand
        go, hp = split_mano_pose(hand["hand_pose"]) if has_pose else (None, None)
        betas = hand.get("betas") if _flag(hand.get("has_betas", 0.0)) else None
        return crop_hand_sample(
            image,
            center,
            side,
            right=_flag(hand["right"]),
            keypoints_2d=hand["keypoints_2d"],
            keypoints_3d=hand.get("keypoints_3d"),
            global_orient=go,
            hand_pose=hp,
            betas=betas,
            has_pose=has_pose,
            name=name,
            crop_size=self.crop_size,
        )


def _torch_worker() -> tuple[int, int] | None:
    """(worker id, worker count) inside a torch DataLoader worker, else None (no torch import)."""
    if "torch" not in sys.modules:
        return None
    info = sys.modules["torch"].utils.data.get_worker_info()
    return None if info is None else (info.id, info.num_workers)
