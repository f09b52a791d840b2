"""`python -m handtex.assets`: build and inspect hand assets and the front-end models.

build-anny   convert Anny's right hand (needs the `assets` extra) into the committed asset
build-mano   convert a user's MANO_RIGHT.pkl (+ UVs) into an asset (needs `assets` for xatlas)
build-mediapipe  convert MediaPipe's palm detector and hand landmark network from the pinned
             wheel into models/mediapipe/*.onnx (needs `mediapipe-build`)
info         print an asset's counts, hash and provenance

(To look at an asset posed and rendered: `python -m training.render.preview`, with torch.)
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys

from handtex.assets.format import DEFAULT_ASSET, load_asset

# subcommand -> (module with add_arguments/run, help); imported lazily so `--help`
# and `info` work without the optional extras.
COMMANDS = {
    "build-anny": ("handtex.assets.build_anny", "build the open default asset from Anny"),
    "build-mano": ("handtex.assets.build_mano", "build an asset from a user's MANO_RIGHT.pkl"),
    "build-mediapipe": (
        "handtex.assets.build_mediapipe",
        "convert MediaPipe's hand networks (pinned wheel) to ONNX under models/mediapipe",
    ),
}


def info(args: argparse.Namespace) -> None:
    asset = load_asset(args.asset)
    summary = {
        "name": asset.name,
        "vertices": asset.num_vertices,
        "faces": asset.num_faces,
        "uv_points": len(asset.uvs),
        "uv_mask_coverage": round(float(asset.uv_mask.mean()), 4),
        "sha256": asset.sha256,
        "provenance": asset.provenance,
    }
    print(json.dumps(summary, indent=2))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m handtex.assets",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="print an asset's counts, hash and provenance")
    p.add_argument("asset", nargs="?", default=DEFAULT_ASSET, help="asset name or .npz path")
    p.set_defaults(func=info)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        p.set_defaults(module=module)
        try:
            importlib.import_module(module).add_arguments(p)
        except ImportError as exc:  # an optional extra is missing: say which
            p.set_defaults(missing=str(exc))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if getattr(args, "missing", None):
        parser.exit(
            2,
            f"{args.command}: a dependency is missing ({args.missing}); install the "
            "`assets` extra for the hand builders\n",
        )
    if hasattr(args, "func"):
        args.func(args)
    else:
        importlib.import_module(args.module).run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
