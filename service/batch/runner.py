"""Items through the pipeline, in this process or in worker processes, each item's failure
caught and recorded (a bad file never stops the run).

Each worker process loads the models once (`Worker`, via the pool's initializer) and then
takes items one at a time; onnxruntime gets `threads` intra-op threads per worker (default:
the cores divided among the workers, so N workers do not fight over the same cores).
Processes are started with `spawn`: onnxruntime's thread pools do not survive a fork.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from handtex.runtime.errors import BadInput, NoHandFound
from service.batch.inputs import InputError, Item, read_image
from service.batch.progress import Progress
from service.batch.summary import Record
from service.batch.video import VideoSettings, process_video
from service.batch.writers import FORMATS, marker_path, write_image_results, write_refusal

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchConfig:
    """Everything a worker needs (picklable: it is sent to each worker process).

    hands: "one" or "all"; side: "auto", "right" or "left"; formats: `writers.FORMATS`.
    model_dir, frontend_dir: None for the core's defaults (`RuntimeSettings`: HANDTEX_*).
    threads: onnxruntime intra-op threads per model in each worker.
    """

    out: Path
    hands: str = "one"
    side: str = "auto"
    formats: tuple[str, ...] = FORMATS
    overwrite: bool = False
    embed_images: bool = False
    model_dir: Path | None = None
    frontend_dir: Path | None = None
    threads: int | None = None
    video: VideoSettings = field(default_factory=VideoSettings)
    log_level: str = "INFO"


class Worker:
    """The loaded pipeline of one process and the processing of one item."""

    def __init__(self, config: BatchConfig):
        from handtex.runtime.encode import TopologyCache
        from handtex.runtime.settings import RuntimeSettings, load_pipeline

        self.config = config
        s = RuntimeSettings()
        self.pipeline = load_pipeline(
            s, config.model_dir, config.frontend_dir, config.threads, concurrency=1
        )
        self.max_pixels = s.max_pixels
        self.cache = TopologyCache()

    def process(self, item: Item, progress: bool = False) -> Record:
        """Reconstruct one item and write its files; never raises for a bad input."""
        cfg = self.config
        start = time.perf_counter()
        marker = marker_path(cfg.out, item.name, cfg.formats)
        if marker.exists() and not cfg.overwrite:
            return Record(item.name, str(item.path), "skipped", outputs=[str(marker)])
        try:
            if item.video:
                return process_video(
                    item.path,
                    item.name,
                    cfg.out,
                    self.pipeline,
                    cfg.side,
                    cfg.hands,
                    cfg.formats,
                    cfg.video,
                    progress,
                )
            return self._image(item, start)
        except (InputError, BadInput) as err:
            reason = str(err)
        except Exception as err:  # noqa: BLE001 - one item's bug must not end the run
            log.exception("%s: unexpected error", item.path)
            reason = f"unexpected {type(err).__name__}: {err}"
        return Record(item.name, str(item.path), "failed", ms=_ms(start), reason=reason)

    def _image(self, item: Item, start: float) -> Record:
        from handtex.runtime.pipeline import StageTimer

        cfg = self.config
        timer = StageTimer()
        with timer.stage("decode"):
            image = read_image(item.path, self.max_pixels)
        try:
            result = self.pipeline.reconstruct_hands(
                image,
                cfg.side,
                None,
                cfg.hands,
                texture=True,
                overlay="overlay" in cfg.formats or cfg.embed_images,
                timer=timer,
                albedo="albedo" in cfg.formats,
            )
        except NoHandFound as err:
            # What /reconstruct answers without a hand: recorded, and counted as done.
            marker = write_refusal(cfg.out, item.name, err.reason, cfg.formats)
            return Record(
                item.name,
                str(item.path),
                "no_hand",
                ms=_ms(start),
                reason=err.reason,
                outputs=[str(marker)],
            )
        with timer.stage("write"):
            written = write_image_results(
                cfg.out,
                item.name,
                result,
                cfg.hands,
                cfg.formats,
                self.cache,
                timer.total(),
                cfg.embed_images,
            )
        return Record(
            item.name,
            str(item.path),
            "done",
            hands=len(result.hands),
            ms=_ms(start),
            outputs=[str(p) for p in written],
        )


def _ms(start: float) -> float:
    return round(1000.0 * (time.perf_counter() - start), 2)


_WORKER: Worker | None = None


def _init_worker(config: BatchConfig) -> None:
    global _WORKER
    logging.basicConfig(
        level=config.log_level,
        format="%(asctime)s %(levelname)s %(name)s[%(process)d]: %(message)s",
    )
    _WORKER = Worker(config)


def _process(item: Item) -> Record:
    assert _WORKER is not None, "worker not initialised"
    return _WORKER.process(item)


def check_models(config: BatchConfig) -> None:
    """Load the models once here, so a missing or wrong model folder is one clear
    `ModelError` before any worker starts, not a failure per item."""
    from handtex.runtime.models import load_models
    from handtex.runtime.settings import RuntimeSettings

    s = RuntimeSettings()
    load_models(config.model_dir or s.model_dir, 1, config.frontend_dir or s.frontend_dir)


def default_threads(workers: int) -> int:
    """onnxruntime threads per worker: the cores shared out, at least one."""
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def run_items(
    items: list[Item], config: BatchConfig, workers: int = 1, progress: bool = True
) -> list[Record]:
    """Process `items` (in this process for workers=1, else a pool); records in item order."""
    if workers <= 1 or len(items) <= 1:
        worker = Worker(config)
        records = []
        single_video = len(items) == 1 and items[0].video
        with Progress(len(items), "batch", "item", progress and not single_video) as bar:
            for item in items:
                records.append(worker.process(item, progress=progress and single_video))
                bar.update(1, records[-1].status)
        return records
    check_models(config)
    by_name: dict[str, Record] = {}
    context = multiprocessing.get_context("spawn")
    with (
        ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_worker, initargs=(config,)
        ) as pool,
        Progress(len(items), "batch", "item", progress) as bar,
    ):
        futures = {pool.submit(_process, item): item for item in items}
        for future in as_completed(futures):
            item = futures[future]
            try:
                record = future.result()
            except Exception as err:  # noqa: BLE001 - a worker that died (e.g. out of memory)
                record = Record(
                    item.name,
                    str(item.path),
                    "failed",
                    reason=f"worker process failed: {type(err).__name__}: {err}",
                )
            by_name[item.name] = record
            bar.update(1, record.status)
    return [by_name[item.name] for item in items]
