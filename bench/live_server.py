"""`python -m service` in a subprocess for the benchmarks and tests: `LiveServer` (torch
blocked, as users run it, on a free port of 127.0.0.1, ready when entered) and the reading of
its `Server-Timing` header. Shared by bench.service's load test and its --photos mode.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHOTO = ROOT / "tests" / "data" / "hand.jpg"
PHOTO_META = ROOT / "tests" / "data" / "hand.json"
# The service process, with torch made unimportable: a stray import fails loudly. A finder
# that refuses it, not sys.modules["torch"] = None, which breaks scipy's "is this a torch
# array?" probes (they look torch up in sys.modules).
BLOCK_TORCH = """
import sys
class _NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError(f"{name} is blocked: the service must not import torch")
sys.meta_path.insert(0, _NoTorch())
"""
BOOT = BLOCK_TORCH + "from service.__main__ import main\nsys.exit(main())\n"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """`python -m service` in a subprocess on 127.0.0.1, ready when the context is entered.

    Attributes:
        url: base URL; process: the Popen; log: its stdout+stderr file.
    """

    def __init__(
        self, model_dir: str | Path, env: dict[str, str] | None = None, ready_timeout: float = 120.0
    ):
        self.model_dir = Path(model_dir)
        self.extra_env = env or {}
        self.ready_timeout = ready_timeout
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.process: subprocess.Popen | None = None
        self._log = tempfile.NamedTemporaryFile("w+", prefix="handtex-serve-", suffix=".log")

    def __enter__(self) -> LiveServer:
        env = {
            **os.environ,
            "HANDTEX_MODEL_DIR": str(self.model_dir),
            "HANDTEX_HOST": "127.0.0.1",
            "HANDTEX_PORT": str(self.port),
            "HANDTEX_LOG_LEVEL": "warning",
            **self.extra_env,
        }
        self.process = subprocess.Popen(
            [sys.executable, "-c", BOOT],
            env=env,
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        try:
            self.wait_ready()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def wait_ready(self) -> None:
        import httpx

        deadline = time.monotonic() + self.ready_timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"service exited ({self.process.returncode}):\n{self.log()}")
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise TimeoutError(f"service not ready after {self.ready_timeout} s:\n{self.log()}")

    def log(self) -> str:
        self._log.flush()
        return Path(self._log.name).read_text()[-4000:]

    def rss_bytes(self) -> int:
        """Resident memory of the server process (Linux /proc)."""
        for line in Path(f"/proc/{self.process.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
        raise RuntimeError("no VmRSS")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()


def server_timings(response) -> dict[str, float]:
    """The `Server-Timing` header (name;dur=ms, ...) as {stage: ms}: the same stages as the
    body's `timings_ms`, read without parsing a half-megabyte JSON body on the client."""
    stages = {}
    for item in response.headers.get("server-timing", "").split(","):
        name, _, duration = item.strip().partition(";dur=")
        if name and duration:
            stages[name] = float(duration)
    return stages
