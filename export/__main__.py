"""`python -m export regressor|completer|keypoint-regressor|all --checkpoint ... --out DIR`:
write the ONNX graphs of ARCHITECTURE.md section 7 (`regressor.onnx`,
`texture_completer.onnx`) and the keypoint regressor (`keypoint_regressor.onnx`, contract in
`export.keypoint_export`), and check onnxruntime against torch on the same inputs before
declaring success (exit 1 if not). `all` is the two image-side graphs."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import torch

from export.onnx_export import (
    COMPLETER_FILE,
    DEFAULT_OPSET,
    REGRESSOR_FILE,
    export_completer,
    export_regressor,
    provenance,
)
from export.parity import ParityError, completer_parity, regressor_parity

log = logging.getLogger("export")

DEFAULT_REGRESSOR = Path("models/regressor.pt")
DEFAULT_COMPLETER = Path("models/texture_completer.pt")
DEFAULT_KEYPOINT_REGRESSOR = Path("models/keypoint_regressor.pt")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m export",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "model",
        choices=["regressor", "completer", "keypoint-regressor", "all"],
        help="what to export",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        help="checkpoint of the one model exported "
        "(regressor: save_regressor's file; completer: save_completer's file)",
    )
    p.add_argument(
        "--regressor-checkpoint",
        type=Path,
        default=DEFAULT_REGRESSOR,
        help=f"regressor checkpoint for `all` (default {DEFAULT_REGRESSOR})",
    )
    p.add_argument(
        "--completer-checkpoint",
        type=Path,
        default=DEFAULT_COMPLETER,
        help=f"completer checkpoint for `all` (default {DEFAULT_COMPLETER})",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--metrics", type=Path, help="JSON file of metrics for the provenance")
    p.add_argument("--opset", type=int, default=DEFAULT_OPSET, help="ONNX opset (>= 17)")
    p.add_argument("--no-parity", action="store_true", help="skip the onnxruntime check")
    p.add_argument(
        "--precision",
        nargs="+",
        choices=["fp16", "int8"],
        default=[],
        help="also write <name>.<precision>.onnx variants, with their accuracy "
        "delta against fp32 (export.precision; fp16 halves the file but runs "
        "somewhat slower than fp32 on onnxruntime's CPU provider)",
    )
    p.add_argument(
        "--token-side",
        type=int,
        default=0,
        help="completer: the layout side at which the service merges the samples its "
        "transformer reads (metadata handtex.token_side; 0, the default: every sample its own "
        "token, as trained; the committed completer's is 112, models/MODEL_CARD.md)",
    )
    p.add_argument("--quiet", action="store_true", help="warnings only")
    args = p.parse_args(argv)
    if args.model == "all" and args.checkpoint is not None:
        p.error("`all` takes --regressor-checkpoint and --completer-checkpoint, not --checkpoint")
    if args.model != "all" and args.checkpoint is None:
        args.checkpoint = {
            "regressor": DEFAULT_REGRESSOR,
            "completer": DEFAULT_COMPLETER,
            "keypoint-regressor": DEFAULT_KEYPOINT_REGRESSOR,
        }[args.model]
    if args.token_side < 0:
        p.error(
            f"--token-side must be 0 (every sample a token) or a layout side, got {args.token_side}"
        )
    if args.model == "keypoint-regressor" and args.precision:
        p.error("--precision is for the image-side graphs (the keypoint regressor is 9 MB)")
    return args


def _load(path: Path) -> dict:
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}: train it first or pass its path")
    return torch.load(path, map_location="cpu", weights_only=False)


def export_regressor_checkpoint(
    checkpoint: Path, out: Path, metrics: dict | None, opset: int, parity: bool
) -> dict:
    """Export `save_regressor`'s `checkpoint` to `out/regressor.onnx`; returns a summary."""
    from handtex.assets.format import load_asset
    from training.regressor_loop import load_regressor

    state = _load(checkpoint)
    model = load_regressor(checkpoint)
    asset = load_asset(state["asset"])
    prov = provenance(checkpoint, state.get("config"), metrics, state.get("step"))
    path = export_regressor(model, out / REGRESSOR_FILE, asset, prov, opset)
    row = {"model": "regressor", "path": str(path)}
    if parity:
        row["parity"] = regressor_parity(model, path)
    return row


def export_completer_checkpoint(
    checkpoint: Path,
    out: Path,
    metrics: dict | None,
    opset: int,
    parity: bool,
    token_side: int = 0,
) -> dict:
    """Export `save_completer`'s `checkpoint` to `out/texture_completer.onnx`."""
    from training.stages.warmup import load_completer

    state = _load(checkpoint)
    model = load_completer(checkpoint)
    prov = provenance(checkpoint, state.get("config"), metrics, state.get("step"))
    path = export_completer(model, out / COMPLETER_FILE, None, prov, opset, token_side)
    row = {"model": "texture_completer", "path": str(path)}
    if parity:
        row["parity"] = completer_parity(model, path)
    return row


def _variant(row: dict, precision: str) -> dict:
    """Write the `precision` variant of `row`'s fp32 graph; its path and accuracy delta."""
    from export.precision import completer_delta, convert, regressor_delta

    src = Path(row["path"])
    out = convert(src, src.with_name(f"{src.stem}.{precision}.onnx"), precision)
    delta = (regressor_delta if row["model"] == "regressor" else completer_delta)(src, out)
    return {"precision": precision, "path": str(out), "accuracy_vs_fp32": delta}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    metrics = json.loads(args.metrics.read_text()) if args.metrics else None
    jobs = []
    if args.model in ("regressor", "all"):
        ckpt = args.checkpoint if args.model == "regressor" else args.regressor_checkpoint
        jobs.append((export_regressor_checkpoint, ckpt))
    if args.model in ("completer", "all"):
        ckpt = args.checkpoint if args.model == "completer" else args.completer_checkpoint
        jobs.append((export_completer_checkpoint, ckpt))
    if args.model == "keypoint-regressor":
        from export.keypoint_export import export_keypoint_regressor_checkpoint

        jobs.append((export_keypoint_regressor_checkpoint, args.checkpoint))
    rows = []
    try:
        for fn, ckpt in jobs:
            extra = {"token_side": args.token_side} if fn is export_completer_checkpoint else {}
            rows.append(fn(ckpt, args.out, metrics, args.opset, not args.no_parity, **extra))
            for precision in args.precision:
                rows[-1].setdefault("variants", []).append(_variant(rows[-1], precision))
    except (FileNotFoundError, ParityError, ValueError) as err:
        log.error("%s", err)
        return 1
    print(json.dumps(rows, indent=2))  # the CLI's result, on stdout
    return 0


if __name__ == "__main__":
    sys.exit(main())
