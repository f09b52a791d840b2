"""A progress bar for long runs: tqdm on a terminal, else a log line every `LOG_EVERY_S`
seconds, so a run under a scheduler (no terminal, a log file) still says how far it is."""

from __future__ import annotations

import logging
import sys
import time

log = logging.getLogger(__name__)

LOG_EVERY_S = 10.0


class Progress:
    """`update(n)` after each unit of work; `close()` at the end (or use it as a context).
    enabled=False: silent (no bar, no log lines)."""

    def __init__(self, total: int | None, desc: str, unit: str = "img", enabled: bool = True):
        self.total, self.desc, self.unit = total, desc, unit
        self.done = 0
        self._start = self._last = time.perf_counter()
        self._bar = None
        self.enabled = enabled
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm  # the `serve` extra's

            self._bar = tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True)

    def update(self, n: int = 1, status: str | None = None) -> None:
        self.done += n
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(n)
            if status:
                self._bar.set_postfix_str(status, refresh=False)
            return
        now = time.perf_counter()
        if now - self._last >= LOG_EVERY_S or (self.total and self.done == self.total):
            self._last = now
            rate = self.done / max(now - self._start, 1e-9)
            of = f"/{self.total}" if self.total else ""
            log.info(
                "%s: %d%s %s (%.2f %s/s)%s",
                self.desc,
                self.done,
                of,
                self.unit,
                rate,
                self.unit,
                f" {status}" if status else "",
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
