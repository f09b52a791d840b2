"""MediaPipe Hands in its own runtime, as a worker process: the anchor `bench service` times
/reconstruct against.

Runs under the side environment's interpreter (`make venv-mediapipe` puts the pinned
mediapipe==0.10.21 wheel and its dependencies in .venv-mediapipe/, apart from the project's
locked venvs), so it imports nothing of HandTex: only mediapipe, numpy and Pillow. It reads
one JSON request per line on stdin, `{"path": "...", "repeat": N}`, and answers one JSON line
per request: `{"decode_ms": ..., "process_ms": [N floats], "hands": n}`. `decode_ms` is the
photo decoded as the service decodes an upload (Pillow, EXIF orientation applied, RGB);
`process_ms` is `Hands.process` on the decoded photo (the legacy solution in static-image
mode: palm detector, then the landmark network on each hand found), timed N times. A request
`{"quit": true}` ends it.

The answers go to the file descriptor the parent gave as stdout; the worker's own fd 1 is
pointed at stderr first, so that nothing mediapipe's C++ side prints can corrupt them.
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import os
import sys
import time

log = logging.getLogger("bench.mediapipe_worker")


def decode(path: str):
    """The photo at `path` -> (H, W, 3) uint8 RGB and the ms it took (file read excluded)."""
    import numpy as np
    from PIL import Image, ImageOps

    with open(path, "rb") as f:
        data = f.read()
    start = time.perf_counter()
    with Image.open(io.BytesIO(data)) as img:
        rgb = np.asarray(ImageOps.exif_transpose(img).convert("RGB"))
    return rgb, 1000.0 * (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="bench/mediapipe_worker.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--max-hands", type=int, default=1, help="Hands(max_num_hands=...): hands per photo"
    )
    parser.add_argument(
        "--model-complexity",
        type=int,
        default=1,
        help="1: the *full* palm and landmark models (the ones HandTex converts)",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # whatever else writes to fd 1 now lands in stderr
    sys.stdout = sys.stderr

    import mediapipe as mp

    hands = mp.solutions.hands.Hands(
        static_image_mode=True,
        max_num_hands=args.max_hands,
        model_complexity=args.model_complexity,
    )
    log.info("mediapipe %s ready", mp.__version__)
    answers.write(json.dumps({"ready": True, "mediapipe": mp.__version__}) + "\n")
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("quit"):
            break
        rgb, decode_ms = decode(request["path"])
        times, found = [], 0
        for _ in range(int(request.get("repeat", 1))):
            start = time.perf_counter()
            result = hands.process(rgb)
            times.append(1000.0 * (time.perf_counter() - start))
            found = len(result.multi_hand_landmarks or [])
        answers.write(
            json.dumps({"decode_ms": decode_ms, "process_ms": times, "hands": found}) + "\n"
        )
    hands.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
