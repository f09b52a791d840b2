"""Parallel generation of synthetic samples into shards (worker functions live here,
importable by name, because spawned workers cannot see a `__main__` module's functions)."""

from __future__ import annotations

import logging
import multiprocessing as mp
from collections.abc import Iterator
from pathlib import Path

from tqdm import tqdm

from training.data.sample import HandSample

log = logging.getLogger(__name__)
_engine = None


def init_worker(
    seed: int, count: int, background_folder: str | None = None, preset_name: str | None = None
) -> None:
    """Build this process's engine once (`preset_name`: a `training.synth.presets` name,
    None for the engine's defaults)."""
    global _engine
    from training.synth.engine import SyntheticHands
    from training.synth.presets import preset

    config = preset(preset_name, count=count, background_folder=background_folder)
    _engine = SyntheticHands(config, seed)


def make_sample(index: int) -> HandSample:
    return _engine[index]


def iter_samples(
    seed: int,
    count: int,
    workers: int = 1,
    background_folder: str | None = None,
    desc="synth",
    preset_name: str | None = None,
) -> Iterator[HandSample]:
    """Samples 0..count-1 in order, from `workers` processes (same bytes for any count)."""
    init = (seed, count, background_folder, preset_name)
    if workers <= 1:
        init_worker(*init)
        yield from tqdm(map(make_sample, range(count)), total=count, desc=desc, unit="sample")
        return
    ctx = mp.get_context("spawn")  # no forked torch state: workers start like a fresh process
    with ctx.Pool(workers, init_worker, init) as pool:
        samples = pool.imap(make_sample, range(count), chunksize=4)
        yield from tqdm(samples, total=count, desc=desc, unit="sample")


def write_shards(
    out: Path,
    seed: int,
    count: int,
    workers: int = 1,
    per_shard: int = 1000,
    background_folder: str | None = None,
    preset_name: str | None = None,
) -> list[Path]:
    """Generate `count` samples into `out/shard-*.tar`; returns the shard paths."""
    from training.data.shards import ShardWriter

    with ShardWriter(out, per_shard) as writer:
        for s in iter_samples(seed, count, workers, background_folder, preset_name=preset_name):
            writer.write(s)
    log.info("wrote %d samples in %d shards under %s", count, len(writer.paths), out)
    return writer.paths
