"""Reduced-precision variants of the exported fp32 graphs, and their accuracy against fp32.

- `fp16`: weights and activations in float16 (`onnxruntime.transformers.float16`,
  `keep_io_types=True`: the inputs and outputs keep the fp32 contract's types), every op
  converted (no block list), then the nodes re-sorted topologically (the converter appends
  its input casts after their consumers; `_toposort`).
- `int8`: dynamic quantisation (`onnxruntime.quantization.quantize_dynamic`, int8 weights,
  activations quantised per call); MatMul/Gemm-type ops only, the rest stays fp32.

Both keep the source's metadata properties and add `handtex.precision`. Accuracy deltas
are measured in onnxruntime against the fp32 graph on the same random inputs: texture L1
in 0-255 units for the completer, per-vertex Euclidean error in metres (and the 2D keypoint
error in crop pixels) for the regressor.

fp16 on onnxruntime's CPUExecutionProvider: most ops have no fp16 CPU kernel, so the session
wraps them in casts and computes in fp32; the variant halves the file and the weights'
memory but runs somewhat slower than fp32 on CPU (a GPU provider is where it pays). The
precision it loses is then mostly the weights' and constants' storage in fp16. In the
completer that is dominated (~97% of the texture error) by the Fourier encoding of UV:
phases 2 pi B uv reach ~190 rad at sigma = 10, where fp16 spacing is 0.125 rad. Keeping
that encoding in fp32 (`node_block_list`) would cut the texture error ~35x, but every such
mixed graph (and a plain fp16 Transpose -> MatMul, as in the attention layers, in
isolation) segfaults onnxruntime 1.32 at session creation under ORT_ENABLE_ALL (in its
NchwcTransformer; disabling ConstantSharing or FuseFp16InitializerToFp32NodeTransformer
avoids it, which a model cannot ask for), while the plain converted graphs load. At
~0.5 / 255 mean and ~2 / 255 max texture error (the committed completer), the plain
conversion is kept. A crash here shows up at export time: `python -m export --precision
fp16` opens the variant for its accuracy delta.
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
    """Sort `graph.node` topologically (the fp16 converter appends its input casts last).

    Stable: repeated passes over the pending nodes, each node emitted exactly once (the
    pass decides ready / not ready per node as it goes, so a node made ready earlier in
    the same pass is emitted then and not carried over to the next pass as well).
    """
    ready = {i.name for i in graph.input} | {t.name for t in graph.initializer} | {""}
    pending, ordered = list(graph.node), []
    while pending:
        rest = []
        for n in pending:
            if all(i in ready for i in n.input):
                ordered.append(n)
                ready.update(n.output)
            else:
                rest.append(n)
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
    fp32: str | Path,
    other: str | Path,
    batch: int = 2,
    length: int = 1000,
    seed: int = 0,
    threads: int | None = None,
) -> dict[str, float]:
    """Texture difference of `other` against `fp32` in 0-255 units: mean L1 and max abs."""
    from export.parity import padded_samples
    from handtex.completer_inputs import graph_feed

    uv, rgb, valid, _ = padded_samples(batch, length, seed)
    reference = _session(Path(fp32), threads)
    inputs = {i.name: list(i.shape) for i in reference.get_inputs()}
    size = int(reference.get_outputs()[0].shape[-1])
    metadata = reference.get_modelmeta().custom_metadata_map  # the surface fill's steps
    feeds = graph_feed(inputs, uv, rgb, valid, size, metadata)  # a residual completer's fills
    a = reference.run(None, feeds)[0].astype(np.float64)
    b = _session(Path(other), threads).run(None, feeds)[0].astype(np.float64)
    diff = np.abs(a - b) * 255.0
    return {
        "texture_l1_255": round(float(diff.mean()), 4),
        "texture_max_255": round(float(diff.max()), 4),
    }


def regressor_delta(
    fp32: str | Path,
    other: str | Path,
    batch: int = 2,
    seed: int = 0,
    threads: int | None = None,
) -> dict[str, float]:
    """Vertex error of `other` against `fp32` (metres): mean and max per-vertex distance;
    and the max 2D keypoint distance (crop pixels)."""
    from export.parity import random_crops

    feeds = {"image": random_crops(batch, seed)}
    names = ["vertices", "keypoints_2d"]
    a = [x.astype(np.float64) for x in _session(Path(fp32), threads).run(names, feeds)]
    b = [x.astype(np.float64) for x in _session(Path(other), threads).run(names, feeds)]
    err = np.linalg.norm(a[0] - b[0], axis=-1)
    kp = np.linalg.norm(a[1] - b[1], axis=-1)
    return {
        "vertex_mean_m": float(f"{err.mean():.3g}"),
        "vertex_max_m": float(f"{err.max():.3g}"),
        "keypoints_2d_max_px": float(f"{kp.max():.3g}"),
    }
