"""What the service returns on held-out synthetic photos: input | overlay | UV texture rows.

Runs the service's own pipeline (`handtex.runtime.pipeline.Pipeline` on
`handtex.runtime.models.load_models`, the same code as POST /reconstruct, torch-free) on
full-image synthetic photos of the held-out seed (never trained on), each with its
ground-truth hand box, and writes one row per photo: the photo cropped around the box, the
overlay (textured mesh blended over the photo) cropped the same way, and the completed 224 x
224 UV texture. Writes docs/<output>.png and
bench/results/<output>.json (per-photo 2D keypoint error and timings).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
DOCS = Path(__file__).resolve().parents[1] / "docs"
log = logging.getLogger("bench.overlay")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model-dir", type=Path, default=Path("models"))
    parser.add_argument("--count", type=int, default=4, help="photos (rows)")
    parser.add_argument("--seed", type=int, default=2_000_003, help="held-out synthetic seed")
    parser.add_argument("--tile", type=int, default=224, help="tile side in pixels")
    parser.add_argument("--output", default="service_overlay")


def _tile(image, box, side: int):
    """The square around `box` (x1, y1, x2, y2), 1.6 x its longer side, resized to `side`."""
    import numpy as np
    from PIL import Image

    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    half = 0.8 * max(box[2] - box[0], box[3] - box[1])
    pil = Image.fromarray(np.ascontiguousarray(image))
    crop = pil.crop((int(cx - half), int(cy - half), int(cx + half), int(cy + half)))
    return np.asarray(crop.resize((side, side), Image.BILINEAR))


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    import numpy as np
    from PIL import Image

    from handtex.command_line import reproducing_command
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline, StageTimer
    from training.synth.engine import SynthConfig, SyntheticHands

    pipeline = Pipeline(load_models(args.model_dir))
    ds = SyntheticHands(SynthConfig(count=args.count), args.seed)
    rows, report = [], []
    for i in range(args.count):
        photo = ds.full_image(i)
        box = np.asarray(photo.bbox, np.float64)
        timer = StageTimer()
        # What /reconstruct does with a box: the landmark network reads the hand, the hand
        # is fitted to it (HANDTEX_MESH=fit), the side is the photo's (a right hand).
        rec = pipeline.reconstruct_hands(photo.image, "right", box, "one", timer=timer).hands[0]
        # the overlay may be downscaled (render_max_side): bring it back to the photo's size
        overlay = np.asarray(Image.fromarray(rec.overlay).resize(photo.image.shape[1::-1]))
        texture = (np.clip(rec.texture, 0, 1) * 255).round().astype(np.uint8)
        texture = np.asarray(Image.fromarray(texture).resize((args.tile, args.tile)))
        rows.append(
            np.concatenate(
                [_tile(photo.image, box, args.tile), _tile(overlay, box, args.tile), texture], 1
            )
        )
        err = np.linalg.norm(rec.keypoints_2d - photo.keypoints_2d[..., :2], axis=-1)
        report.append(
            {
                "index": i,
                "box": box.round(1).tolist(),
                "keypoint_error_px_mean": round(float(err.mean()), 2),
                "box_side_px": round(float((box[2:] - box[:2]).max()), 1),
                "timings_ms": timer.total(),
            }
        )
    DOCS.mkdir(exist_ok=True)
    Image.fromarray(np.concatenate(rows, 0)).save(DOCS / f"{args.output}.png")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(
        json.dumps(
            {
                "what": __doc__.strip().splitlines()[0],
                "model_dir": str(args.model_dir),
                "seed": args.seed,
                "photos": report,
                "command": reproducing_command(
                    "python -m bench overlay", add_arguments, args, ("count", "seed")
                ),
            },
            indent=1,
        )
    )
    log.info("wrote %s", DOCS / f"{args.output}.png")
    return 0
