"""Torch datasets over HandSamples: tensors, collate, (index, epoch) keys, endless streams."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from training.augment import AugmentConfig
from training.data.torch_dataset import HandDataset, HandIterableDataset, collate, to_tensors
from training.distributed import DistInfo
from training.regressor_loop import TrainConfig, loader
from training.synth.engine import SynthConfig, SyntheticHands


@pytest.fixture(scope="module")
def samples():
    torch.set_num_threads(1)
    ds = SyntheticHands(SynthConfig(count=3), seed=5)
    return [ds[i] for i in range(3)]


def test_tensors_and_collate_without_vertices(samples):
    real = dataclasses.replace(samples[0], vertices=None, intrinsics=None, hand_mask=None)
    batch = collate([to_tensors(real), to_tensors(samples[1])])
    assert batch["image"].shape == (2, 256, 256, 3) and batch["image"].dtype == torch.uint8
    assert batch["vertices"].shape == (2, 0, 3)  # not every sample has them
    assert batch["has_mask"].tolist() == [False, True]
    assert batch["intrinsics"][0, 0, 0] == 5000.0  # the regressor's crop camera


def test_epoch_key_changes_the_augmentation(samples):
    ds = HandDataset(samples, AugmentConfig(), seed=0)
    assert torch.equal(ds[(1, 0)]["image"], ds[(1, 0)]["image"])
    assert not torch.equal(ds[(1, 0)]["image"], ds[(1, 1)]["image"])


def test_stream_cycles_epochs_and_shards_ranks(samples):
    ds = HandIterableDataset(samples, AugmentConfig(enabled=False))
    batches = loader(ds, TrainConfig(batch_size=1), 0, 0, DistInfo(rank=1, world_size=2))
    names = [next(batches)["keypoints_2d"][0, 0, 0].item() for _ in range(3)]
    assert names[0] == names[1] == names[2] == samples[1].keypoints_2d[0, 0]  # rank 1 of 2
