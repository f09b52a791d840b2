"""Data-parallel training through `torchrun` (DDP), and the single-process fallback.

`torchrun --nproc_per_node=N -m training.run --config ...` sets RANK / WORLD_SIZE /
LOCAL_RANK; `init()` then joins the process group (NCCL on GPUs, Gloo on CPU) and returns
this process's `DistInfo`. Outside torchrun it returns rank 0 of 1 and touches nothing.
Convention: only rank 0 logs scalars, writes checkpoints and final weights (`is_main`);
every rank resumes from the same checkpoint, and `StepBatchSampler` shards each step's batch.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch.utils.data import Sampler


@dataclass
class DistInfo:
    """rank, world_size, local_rank and the device this process trains on."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def init(device: str = "auto") -> DistInfo:
    """Join torchrun's process group when launched by it; pick the device ("auto": CUDA when
    available)."""
    use_cuda = torch.cuda.is_available() if device == "auto" else device.startswith("cuda")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo(device=torch.device("cuda" if use_cuda else "cpu"))
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo")
    dev = torch.device(f"cuda:{local}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    return DistInfo(rank=rank, world_size=world, local_rank=local, device=dev)


def wrap(model: torch.nn.Module, info: DistInfo) -> torch.nn.Module:
    """DDP-wrapped model under torchrun (unused parameters allowed: frozen parts), else as is."""
    if not info.enabled:
        return model
    ids = [info.local_rank] if info.device.type == "cuda" else None
    return torch.nn.parallel.DistributedDataParallel(
        model, device_ids=ids, find_unused_parameters=True
    )


class StepBatchSampler(Sampler):
    """Batches of (index, epoch) keys for steps [start, steps): step s reads slice s of the
    concatenated per-epoch permutations (seeded by (seed, epoch)), and under DDP each rank keeps
    every world_size-th key of it, as DistributedSampler shards an epoch. A batch is a function
    of the step alone, so a resumed run reads exactly the batches an uninterrupted one would.
    `batch_size` is per rank."""

    def __init__(
        self,
        n: int,
        batch_size: int,
        seed: int,
        start: int,
        steps: int,
        info: DistInfo | None = None,
    ) -> None:
        self.n, self.batch, self.seed, self.start, self.steps = n, batch_size, seed, start, steps
        self.info = info or DistInfo()
        self.per_step = batch_size * self.info.world_size

    def _perm(self, epoch: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        return torch.randperm(self.n, generator=g)

    def __iter__(self):
        cache: dict[int, torch.Tensor] = {}
        for step in range(self.start, self.steps):
            flat = range(step * self.per_step, (step + 1) * self.per_step)
            keys = []
            for pos in list(flat)[self.info.rank :: self.info.world_size]:
                epoch = pos // self.n
                if epoch not in cache:
                    cache = {epoch: self._perm(epoch)}
                keys.append((int(cache[epoch][pos % self.n]), epoch))
            yield keys

    def __len__(self) -> int:
        return max(0, self.steps - self.start)


def barrier(info: DistInfo) -> None:
    """Wait for every rank (e.g. until rank 0 has written a stage's output)."""
    if info.enabled:
        dist.barrier()


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    return model.module if hasattr(model, "module") else model


def all_reduce_mean(value: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Mean over ranks (for logging), identity when single-process."""
    if info.enabled:
        value = value.detach().clone()
        dist.all_reduce(value)
        value /= info.world_size
    return value
