"""`python -m service`: serve the HandTex API with uvicorn (torch-free).

Settings come from the environment (HANDTEX_HOST, HANDTEX_PORT, HANDTEX_MODEL_DIR,
HANDTEX_THREADS, HANDTEX_CONCURRENCY, HANDTEX_MAX_BYTES, HANDTEX_MAX_PIXELS,
HANDTEX_MAX_SAMPLES, HANDTEX_TEXTURE_SAMPLES, HANDTEX_RENDER_MAX_SIDE, HANDTEX_API_KEY,
HANDTEX_LOG_LEVEL, HANDTEX_FRONTEND_DIR); the options below override them. The model
folder must hold regressor.onnx and texture_completer.onnx (`python -m export all --out DIR`
writes them); the hand detector and landmark network (MediaPipe's, as ONNX) come from
models/mediapipe unless HANDTEX_FRONTEND_DIR says otherwise.
Once up: the demo page at /, the API reference at /docs, readiness at /readyz.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from handtex.runtime.models import ModelError, load_models
from service.config import Settings

log = logging.getLogger("service")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m service",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--host", help="interface to bind (default HANDTEX_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (default HANDTEX_PORT or 8000)")
    p.add_argument(
        "--model-dir",
        type=Path,
        help="folder with the two ONNX models "
        "(default HANDTEX_MODEL_DIR or the checkout's models/)",
    )
    p.add_argument(
        "--frontend-dir",
        type=Path,
        help="folder with the palm detector and landmark "
        "ONNX models (default HANDTEX_FRONTEND_DIR or models/mediapipe)",
    )
    p.add_argument("--threads", type=int, help="onnxruntime intra-op threads per model")
    p.add_argument(
        "--log-level",
        choices=["critical", "error", "warning", "info", "debug"],
        help="log level (default HANDTEX_LOG_LEVEL or info)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="load and warm up the models, print "
        "their description as JSON and exit (0 if they can be served)",
    )
    return p.parse_args(argv)


def settings_from(args: argparse.Namespace) -> Settings:
    """Environment settings with the command line's overrides."""
    overrides = {k: v for k, v in vars(args).items() if v is not None and k != "check"}
    return Settings(**overrides)


M_ARENA_MAX = -8  # glibc's mallopt parameter number (malloc.h)
MALLOC_ARENAS = 2


def limit_malloc_arenas(arenas: int = MALLOC_ARENAS) -> bool:
    """Cap glibc's malloc arenas (what MALLOC_ARENA_MAX=2 does), unless the environment set it.

    glibc gives each new thread that allocates concurrently its own arena (up to 8 per core);
    the server computes in a pool of threads, each arena keeps the memory of the photos and
    crops it once held, and resident memory climbs in steps for a long while. Two arenas keep
    it level at no measured cost. Returns whether the cap was applied (False off glibc).
    """
    import ctypes
    import os

    if "MALLOC_ARENA_MAX" in os.environ:
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(M_ARENA_MAX, arenas))
    except (OSError, AttributeError):
        return False


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    settings = settings_from(args)
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    if limit_malloc_arenas():
        log.debug("malloc arenas capped at %d", MALLOC_ARENAS)
    if args.check:
        try:
            models = load_models(
                settings.model_dir,
                settings.threads,
                settings.frontend_dir,
                settings.ort_cache_dir,
                settings.split_crops,
                spinning=settings.spinning,
            )
            models.warm_up()
        except ModelError as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
        print(json.dumps(models.describe(), indent=2, default=str))
        return 0
    # Fail before binding the port when the models are plainly absent: the most likely
    # first-run mistake, and /readyz would only say it later.
    for name in ("regressor.onnx", "texture_completer.onnx"):
        if not (settings.model_dir / name).is_file():
            print(
                f"error: {settings.model_dir / name} not found; export the models with "
                "`python -m export all --out DIR` or set HANDTEX_MODEL_DIR",
                file=sys.stderr,
            )
            return 2
    import uvicorn

    from service.app import create_app

    log.info(
        "serving %s on http://%s:%d (docs at /docs)",
        settings.model_dir,
        settings.host,
        settings.port,
    )
    uvicorn.run(
        create_app(settings), host=settings.host, port=settings.port, log_level=settings.log_level
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
