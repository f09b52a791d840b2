"""What a timing depends on (the machine, the libraries, how busy it was) and the one timing loop
every benchmark uses."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo, else what `platform` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load_average() -> list[float] | None:
    """1/5/15-minute load: timings on a shared machine are only as good as its idleness."""
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


def onnx_machine_info() -> dict:
    """CPU model, core count, onnxruntime version and load: for benches that run only the
    ONNX models (no torch import)."""
    import onnxruntime as ort

    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "onnxruntime": ort.__version__,
        "loadavg_1_5_15": load_average(),
    }


def machine_info() -> dict:
    """CPU model, core count, torch version and threads: what a timing depends on."""
    import torch

    info = {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
    if torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name()
    if load_average() is not None:
        info["loadavg_1_5_15"] = load_average()
    return info


def timed_runs(fn: Callable[[], object], repeats: int, warmup: int) -> list[float]:
    """Milliseconds of each of `repeats` calls of `fn`, after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        runs.append(1000.0 * (time.perf_counter() - start))
    return runs
