"""Runtime parity: onnxruntime against torch eager on the same inputs (fp32).

Tolerances (max abs difference): `TEXTURE_ATOL` for completer textures, `VERTEX_ATOL`
metres for regressor `vertices` and `joints`. The other regressor outputs are reported,
with looser bounds in `REGRESSOR_ATOL` (`keypoints_2d` are pixels through f = 5000, so a
1e-5 m vertex difference is already ~1e-3 px at the crop's depth scale).

Dynamic shapes are exercised for B in `BATCHES` and L in `LENGTHS`; "padded samples are
ignored" is checked by running each padded row alone, unpadded, through the same graph.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from handtex.camera import CROP_SIZE
from handtex.completer_inputs import SAMPLE_INPUTS, completer_feed
from handtex.surface_fill import default_surface_graph
from training.texture.completer import TEXTURE_SIZE

log = logging.getLogger(__name__)

TEXTURE_ATOL = 1e-4
VERTEX_ATOL = 1e-5
REGRESSOR_ATOL = {
    "vertices": VERTEX_ATOL,
    "joints": VERTEX_ATOL,
    "keypoints_2d": 1e-2,  # pixels
    "cam": 1e-4,
    "global_orient": 1e-4,
    "hand_pose": 1e-4,
    "betas": 1e-4,
}
BATCHES = (1, 3)
LENGTHS = (1, 37, 5000)


class ParityError(AssertionError):
    """onnxruntime and torch disagree beyond the tolerance."""


def session(path: str | Path, threads: int | None = None):
    """An onnxruntime CPU `InferenceSession` for `path` (`threads` intra-op threads)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def random_crops(batch: int, seed: int = 0) -> np.ndarray:
    """(batch, 256, 256, 3) uint8 random RGB crops."""
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (batch, CROP_SIZE, CROP_SIZE, 3), dtype=np.uint8)


def padded_samples(
    batch: int, length: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """A padded sample batch: uv (B, L, 2), rgb (B, L, 3) float32, valid (B, L) bool, and
    each row's valid count. Row i keeps its first max(1, L - i L // B) samples; the padded
    tail holds garbage (uv outside [0, 1], rgb far outside [0, 1]) that must not matter."""
    rng = np.random.default_rng(seed)
    uv = rng.random((batch, length, 2), dtype=np.float32)
    rgb = rng.random((batch, length, 3), dtype=np.float32)
    counts = [max(1, length - i * length // batch) for i in range(batch)]
    valid = np.zeros((batch, length), bool)
    for i, n in enumerate(counts):
        valid[i, :n] = True
        uv[i, n:] = rng.uniform(-3.0, 4.0, (length - n, 2))
        rgb[i, n:] = rng.uniform(-50.0, 50.0, (length - n, 3))
    return uv, rgb, valid, counts


def _max_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64)))) if a.size else 0.0


def regressor_parity(
    model: nn.Module,
    onnx_path: str | Path,
    batches: Iterable[int] = BATCHES,
    seed: int = 0,
    check: bool = True,
) -> dict[str, float]:
    """Max abs difference per output (`ONNX_OUTPUT_NAMES`) between `regressor.onnx` in
    onnxruntime and `model` (a `Regressor`) in torch, over random uint8 crops
    (B, 256, 256, 3) for each B in `batches`. Raises `ParityError` past `REGRESSOR_ATOL`
    when `check`."""
    from training.models.regressor import ONNX_INPUT_NAME, ONNX_OUTPUT_NAMES

    sess = session(onnx_path)
    model = model.eval()
    worst = dict.fromkeys(ONNX_OUTPUT_NAMES, 0.0)
    for b in batches:
        crops = random_crops(b, seed + b)
        got = sess.run(list(ONNX_OUTPUT_NAMES), {ONNX_INPUT_NAME: crops})
        with torch.no_grad():
            want = model(torch.from_numpy(crops)).onnx_outputs()
        for name, g, w in zip(ONNX_OUTPUT_NAMES, got, want, strict=True):
            if g.shape != tuple(w.shape):
                raise ParityError(f"{name}: onnx shape {g.shape} != torch {tuple(w.shape)}")
            worst[name] = max(worst[name], _max_abs(g, w.numpy()))
    log.info("regressor parity (B in %s): %s", list(batches), worst)
    if check:
        _check(worst, REGRESSOR_ATOL, "regressor")
    return worst


def completer_parity(
    model: nn.Module,
    onnx_path: str | Path,
    batches: Iterable[int] = BATCHES,
    lengths: Iterable[int] = LENGTHS,
    seed: int = 0,
    check: bool = True,
) -> dict[str, float]:
    """Parity of `texture_completer.onnx` against `model` (a `TextureCompleter`).

    For each B in `batches` and L in `lengths`, a `padded_samples` batch goes through both;
    each padded row is also run alone without its padding through onnxruntime. Returns
    {"texture": max |onnx - torch| (B, 3, 224, 224) over all shapes, "padding": max
    |padded row - unpadded row|, and for a residual completer "parts": max |its two parts
    run in turn - the whole graph|}; raises `ParityError` past `TEXTURE_ATOL` when `check`
    (or when that completer's parts are missing or stale).
    """
    from handtex.runtime.models import load_completer_parts, model_file

    sess = session(onnx_path)
    model = model.eval()
    worst = {"texture": 0.0, "padding": 0.0}
    parts = None
    if len(model.input_names) > len(SAMPLE_INPUTS):  # a residual completer: its two parts
        parts = load_completer_parts(model_file(Path(onnx_path), sess))
        if parts is None:
            raise ParityError(
                f"{onnx_path}: its two parts are missing or were cut from another file"
            )
        worst["parts"] = 0.0
    for b in batches:
        for length in lengths:
            uv, rgb, valid, counts = padded_samples(b, length, seed + 7 * b + length)
            feed = _completer_feed(model, uv, rgb, valid)
            (got,) = sess.run(["texture"], feed)
            with torch.no_grad():
                want = model(*(torch.from_numpy(feed[n]) for n in model.input_names)).numpy()
            if got.shape != want.shape:
                raise ParityError(f"texture: onnx shape {got.shape} != torch {want.shape}")
            worst["texture"] = max(worst["texture"], _max_abs(got, want))
            if parts is not None:  # the parts in turn give the whole graph's texture
                samples = {n: feed[n] for n in SAMPLE_INPUTS}
                split = parts.run(samples, lambda feed=feed: feed)
                worst["parts"] = max(worst["parts"], _max_abs(split, got))
            for i, n in enumerate(counts):
                if n == length:
                    continue
                feed = _completer_feed(
                    model, uv[i : i + 1, :n], rgb[i : i + 1, :n], valid[i : i + 1, :n]
                )
                (alone,) = sess.run(["texture"], feed)
                worst["padding"] = max(worst["padding"], _max_abs(got[i : i + 1], alone))
    log.info("completer parity (B in %s, L in %s): %s", list(batches), list(lengths), worst)
    if check:
        _check(worst, dict.fromkeys(worst, TEXTURE_ATOL), "completer")
    return worst


def _completer_feed(model, uv, rgb, valid) -> dict[str, np.ndarray]:
    """`model`'s inputs (`TextureCompleter.input_names`) for these samples, on the default
    asset's layout."""
    return completer_feed(
        model.input_names,
        uv,
        rgb,
        valid,
        TEXTURE_SIZE,
        lambda: default_surface_graph(model.config.surface_size),
        model.surface_steps,
    )


def _check(worst: dict[str, float], atol: dict[str, float], what: str) -> None:
    bad = {k: v for k, v in worst.items() if v > atol[k]}
    if bad:
        raise ParityError(
            f"{what}: onnxruntime differs from torch beyond tolerance: "
            + ", ".join(f"{k} {v:.3g} > {atol[k]:.0e}" for k, v in bad.items())
        )
