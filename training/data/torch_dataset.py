"""Torch datasets over any `HandSample` source, and the collate that batches them.

Sources (`DataConfig.source`): "synthetic" (`SyntheticHands`, rendered on the fly, or all held
in memory when `cache` is set: ~35 ms a sample, so small training sets are rendered once),
"shards" (our `ShardReader` shards) and "hamer" (HaMeR webdataset shards, iterable only).
Every item is augmented by `training.augment` with the draw of (seed, index, epoch); call
`set_epoch` each epoch. A batch is a dict of tensors (B leading), see `to_tensors`.
Samples without intrinsics get the regressor's crop camera (f = FOCAL_LENGTH, centre),
samples without a hand mask an all-False one with `has_mask` = False.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset
from tqdm import tqdm

from handtex.camera import CROP_SIZE, FOCAL_LENGTH, intrinsics
from training.augment import AugmentConfig, augment
from training.data.sample import HandSample

log = logging.getLogger(__name__)

SOURCES = ("synthetic", "shards", "hamer")


@dataclass
class DataConfig:
    """Where training samples come from.

    Attributes:
        source: "synthetic", "shards" (paths/globs of ShardWriter shards) or "hamer"
            (HaMeR webdataset tar URLs/brace patterns).
        seed: the synthetic stream's seed (training and held-out never share one).
        count: synthetic dataset length.
        cache: render/read the whole (map-style) source into memory once.
        paths: shard paths for "shards" / "hamer".
        augment: `AugmentConfig`.
    """

    source: str = "synthetic"
    seed: int = 0
    count: int = 10000
    cache: bool = False
    paths: list[str] = field(default_factory=list)
    augment: AugmentConfig = field(default_factory=AugmentConfig)


def to_tensors(sample: HandSample) -> dict[str, torch.Tensor]:
    """One sample as tensors: image (S, S, 3) uint8; keypoints_2d (21, 3); keypoints_3d (21, 4);
    visible (21,) bool; global_orient (3,), hand_pose (45,) axis-angle; betas (10,); has_pose,
    has_betas, has_mask () bool; intrinsics (3, 3); hand_mask (S, S) bool; vertices (V, 3)
    (zeros (0, 3) when unknown)."""
    s = sample.image.shape[0]
    k = (
        sample.intrinsics
        if sample.intrinsics is not None
        else intrinsics(FOCAL_LENGTH, (s / 2, s / 2))
    )
    mask = sample.hand_mask if sample.hand_mask is not None else np.zeros((s, s), bool)
    verts = sample.vertices if sample.vertices is not None else np.zeros((0, 3), np.float32)
    f = torch.float32
    return {
        "image": torch.from_numpy(np.ascontiguousarray(sample.image)),
        "keypoints_2d": torch.as_tensor(sample.keypoints_2d, dtype=f),
        "keypoints_3d": torch.as_tensor(sample.keypoints_3d, dtype=f),
        "visible": torch.as_tensor(sample.keypoint_visible, dtype=torch.bool),
        "global_orient": torch.as_tensor(sample.global_orient, dtype=f).reshape(3),
        "hand_pose": torch.as_tensor(sample.hand_pose, dtype=f).reshape(45),
        "betas": torch.as_tensor(sample.betas, dtype=f).reshape(10),
        "has_pose": torch.tensor(bool(sample.has_pose)),
        "has_betas": torch.tensor(bool(sample.has_betas)),
        "has_mask": torch.tensor(sample.hand_mask is not None),
        "intrinsics": torch.as_tensor(np.asarray(k), dtype=f),
        "hand_mask": torch.from_numpy(np.ascontiguousarray(mask)),
        "vertices": torch.as_tensor(verts, dtype=f),
    }


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack per-sample dicts; `vertices` stay (B, 0, 3) unless every sample has them."""
    out = {}
    for key in items[0]:
        values = [it[key] for it in items]
        if key == "vertices" and len({v.shape for v in values}) > 1:
            values = [v.new_zeros(0, 3) for v in values]
        out[key] = torch.stack(values)
    return out


class HandDataset(Dataset):
    """Map-style: item i = `to_tensors(augment(source[i], seed, i, epoch))`."""

    def __init__(
        self,
        source: Sequence[HandSample],
        augment_cfg: AugmentConfig | None = None,
        seed: int = 0,
        cache: bool = False,
    ) -> None:
        self.augment_cfg = augment_cfg or AugmentConfig(enabled=False)
        self.seed = seed
        self.epoch = 0
        if cache:
            source = [
                source[i] for i in tqdm(range(len(source)), desc="caching samples", leave=False)
            ]
        self.source = source

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, torch.Tensor]:
        """key: an index (at `self.epoch`) or an (index, epoch) pair (from a batch sampler, so
        that DataLoader workers need no epoch state)."""
        index, epoch = key if isinstance(key, tuple) else (key, self.epoch)
        sample = augment(self.source[index], self.augment_cfg, self.seed, index, epoch)
        return to_tensors(sample)


class HandIterableDataset(IterableDataset):
    """Iterable-style (HaMeR shards): the n-th sample read gets draw (seed, n, epoch). Under
    DDP set `rank` / `world_size`: each rank keeps every world_size-th sample."""

    def __init__(self, source, augment_cfg: AugmentConfig | None = None, seed: int = 0) -> None:
        self.source = source
        self.augment_cfg = augment_cfg or AugmentConfig(enabled=False)
        self.seed = seed
        self.epoch = 0
        self.rank, self.world_size = 0, 1

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        for n, sample in enumerate(self.source):
            if n % self.world_size != self.rank:
                continue
            yield to_tensors(augment(sample, self.augment_cfg, self.seed, n, self.epoch))


def build_dataset(cfg: DataConfig, seed: int = 0) -> HandDataset | HandIterableDataset:
    """The dataset a `DataConfig` names; `seed` seeds the augmentation stream."""
    if cfg.source == "synthetic":
        from training.synth.engine import SynthConfig, SyntheticHands

        source = SyntheticHands(SynthConfig(count=cfg.count, crop_size=CROP_SIZE), cfg.seed)
        return HandDataset(source, cfg.augment, seed, cfg.cache)
    if cfg.source == "shards":
        from training.data.shards import ShardReader

        return HandDataset(ShardReader(cfg.paths), cfg.augment, seed, cfg.cache)
    if cfg.source == "hamer":
        from training.data.hamer_shards import HamerShards

        return HandIterableDataset(HamerShards(cfg.paths, min_keypoints=5), cfg.augment, seed)
    raise ValueError(f"data.source must be one of {SOURCES}; got {cfg.source!r}")
