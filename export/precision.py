"""Reduced-precision variants of the exported fp32 graphs, and their accuracy against fp32.

- `fp16`: weights and activations in float16 (`onnxruntime.transformers.float16`,
  `keep_io_types=True`: the inputs and outputs keep the fp32 contract's types).
- `int8`: dynamic quantisation (`onnxruntime.quantization.quantize_dynamic`, int8 weights,
  activations quantised per call); MatMul/Gemm-type ops only, the rest stays fp32.

Both keep the source's metadata properties and add `handtex.precision`. Accuracy deltas
are measured in onnxruntime against the fp32 graph on the same random inputs: texture L1
in 0-255 units for the completer, per-vertex Euclidean error in metres for the regressor.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

PRECISIONS = ("fp32", "fp16", "int8")


def _metadata(path: Path) -> dict[str, str]:
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return {p.key: p.value for p in model.metadata_props}


def _set_metadata(model, meta: dict[str, str], precision: str) -> None:
    del model.metadata_props[:]
    for key, value in {**meta, "handtex.precision": precision}.items():
        model.metadata_props.add(key=key, value=value)


def _toposort(graph) -> None:
    """Sort `graph.node` topologically (the fp16 converter appends its input casts last)."""
    ready = {i.name for i in graph.input} | {t.name for t in graph.initializer} | {""}
    pending, ordered = list(graph.node), []
    while pending:
        rest = [n for n in pending if not all(i in ready for i in n.input)]
        for n in pending:
            if all(i in ready for i in n.input):
                ordered.append(n)
                ready.update(n.output)
        if len(rest) == len(pending):
            raise ValueError("graph has a cycle or an undefined input")
        pending = rest
    copies = [type(n)() for n in ordered]
    for c, n in zip(copies, ordered, strict=True):
        c.CopyFrom(n)
    del graph.node[:]
    graph.node.extend(copies)


def convert(src: str | Path, dst: str | Path, precision: str) -> Path:
    """Write the `precision` variant ("fp16" | "int8") of the fp32 graph `src` to `dst`."""
    import onnx

    src, dst = Path(src), Path(dst)
    if precision not in ("fp16", "int8"):
        raise ValueError(f"precision must be fp16 or int8, got {precision!r}")
    dst.parent.mkdir(parents=True, exist_ok=True)
    meta = _metadata(src)
    if precision == "fp16":
        from onnxruntime.transformers.float16 import convert_float_to_float16

        model = convert_float_to_float16(onnx.load(str(src)), keep_io_types=True)
        _toposort(model.graph)
    else:
        from onnxruntime.quantization import QuantType, quantize_dynamic

        quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8)
        model = onnx.load(str(dst))
    _set_metadata(model, meta, precision)
    onnx.save_model(model, str(dst))
    onnx.checker.check_model(str(dst))
    log.info("wrote %s (%s)", dst, precision)
    return dst


def _session(path: Path, threads: int | None):
    from export.parity import session

    return session(path, threads)


def completer_delta(
    fp32: str | Path, other: str | Path, batch: int = 2, length: int = 1000, seed: int = 0,
    threads: int | None = None,
) -> dict[str, float]:
    """Texture difference of `other` against `fp32` in 0-255 units: mean L1 and max abs."""
    from export.parity import padded_samples

    uv, rgb, valid, _ = padded_samples(batch, length, seed)
    feeds = {"uv": uv, "rgb": rgb, "valid": valid}
    a = _session(Path(fp32), threads).run(None, feeds)[0].astype(np.float64)
    b = _session(Path(other), threads).run(None, feeds)[0].astype(np.float64)
    diff = np.abs(a - b) * 255.0
    return {"texture_l1_255": round(float(diff.mean()), 4),
            "texture_max_255": round(float(diff.max()), 4)}  # fmt: skip


def regressor_delta(
    fp32: str | Path, other: str | Path, batch: int = 2, seed: int = 0,
    threads: int | None = None,
) -> dict[str, float]:
    """Vertex error of `other` against `fp32` (metres): mean and max per-vertex distance."""
    from export.parity import random_crops

    feeds = {"image": random_crops(batch, seed)}
    a = _session(Path(fp32), threads).run(["vertices"], feeds)[0].astype(np.float64)
    b = _session(Path(other), threads).run(["vertices"], feeds)[0].astype(np.float64)
    err = np.linalg.norm(a - b, axis=-1)
    return {"vertex_mean_m": float(f"{err.mean():.3g}"), "vertex_max_m": float(f"{err.max():.3g}")}
