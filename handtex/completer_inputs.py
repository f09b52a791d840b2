"""The texture completer's inputs beyond its samples, built from the samples in numpy.

A completer graph takes `uv`, `rgb`, `valid` and, by the names it declares:
- `fill` (B, 4, T, T): a residual completer's nearest fill by UV distance
  (`handtex.texture_fill.completer_fills`);
- `surface_fill` or `surface_fill_extended` (B, 4, T, T): its surface branch's nearest fill
  along the hand's surface, smoothed, and for the second extended, by the steps the graph
  was trained on (`handtex.surface_fill.surface_fills`, `SurfaceSteps.of_graph`).
One function builds that feed for every caller (the service, export parity, the benches), so
they cannot disagree about what a graph is fed; its two halves (`sample_feed`, `fill_feed`)
are apart for the service, which computes the fills while the graph's first part runs. The
service feeds a graph's transformer the samples merged per texel when the graph's metadata
asks for it (`token_feed`, `handtex.onnx_format.TOKEN_SIDE_KEY`); the fills read every
sample.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np

from handtex.surface_fill import SURFACE_INPUTS, SurfaceGraph, SurfaceSteps, surface_fills
from handtex.texture_fill import COMPLETER_FILL_INPUT, completer_fills

SAMPLE_INPUTS = ("uv", "rgb", "valid")


def completer_input_names(fill: bool, surface: str | None) -> tuple[str, ...]:
    """A completer's inputs in its `forward`'s order; `surface`: its surface input's name
    (a key of `SURFACE_INPUTS`), or None."""
    if surface is not None and surface not in SURFACE_INPUTS:
        raise ValueError(f"unknown surface input {surface!r}: one of {sorted(SURFACE_INPUTS)}")
    return (
        *SAMPLE_INPUTS,
        *((COMPLETER_FILL_INPUT,) if fill else ()),
        *((surface,) if surface else ()),
    )


def surface_side(inputs: dict[str, list], texture_size: int) -> int:
    """The layout side T of a completer graph's surface input, read from its declared shape
    (B, 4, T, T) among `inputs` (name -> shape, as onnxruntime lists them); `texture_size`
    when it declares none or leaves the side symbolic."""
    for name in SURFACE_INPUTS:
        if name in inputs and isinstance(inputs[name][-1], int):
            return inputs[name][-1]
    return texture_size


def graph_feed(
    inputs: dict[str, list],
    uv: np.ndarray,
    rgb: np.ndarray,
    valid: np.ndarray,
    size: int,
    metadata: Mapping[str, str] | None = None,
) -> dict[str, np.ndarray]:
    """`completer_feed` for a completer graph declaring `inputs` (name -> shape) with
    `metadata` (its properties: the surface fill's steps) on the default asset's layout
    (`default_surface_graph`), texture side `size`: what the export's checks and the benches
    feed an .onnx file."""
    return {**sample_feed(uv, rgb, valid), **graph_fills(inputs, uv, rgb, valid, size, metadata)}


def graph_fills(
    inputs: dict[str, list],
    uv: np.ndarray,
    rgb: np.ndarray,
    valid: np.ndarray,
    size: int,
    metadata: Mapping[str, str] | None = None,
) -> dict[str, np.ndarray]:
    """The fills' part of `graph_feed` (`fill_feed` on the default asset's layout, at the
    side the graph's surface input declares, by the steps its metadata names)."""
    from handtex.surface_fill import default_surface_graph

    side = surface_side(inputs, size)
    steps = graph_surface_steps(inputs, metadata)
    return fill_feed(inputs, uv, rgb, valid, size, lambda: default_surface_graph(side), steps)


def graph_surface_steps(
    names: Iterable[str], metadata: Mapping[str, str] | None
) -> SurfaceSteps | None:
    """The `SurfaceSteps` of a graph declaring input `names` with `metadata`; None for a
    graph without a surface input."""
    names = set(names)
    surface = [n for n in SURFACE_INPUTS if n in names]
    return SurfaceSteps.of_graph(surface[0], metadata) if surface else None


def completer_feed(
    names: Iterable[str],
    uv: np.ndarray,
    rgb: np.ndarray,
    valid: np.ndarray,
    size: int,
    surface: Callable[[], SurfaceGraph],
    steps: SurfaceSteps | None = None,
) -> dict[str, np.ndarray]:
    """The feed of a completer declaring `names`: uv (B, L, 2), rgb (B, L, 3) in [0, 1],
    valid (B, L) bool, plus each fill it declares at texture side `size`. `surface` gives the
    layout's `SurfaceGraph`, called only for a graph that takes a surface fill, and `steps`
    how its fill is made (None: the defaults of its input's name)."""
    fills = fill_feed(names, uv, rgb, valid, size, surface, steps)
    return {**sample_feed(uv, rgb, valid), **fills}


def merge_samples(
    uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray, side: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The valid samples of each row merged per texel of a side x side layout: uv (B, L, 2),
    rgb (B, L, 3), valid (B, L) bool -> (B, N, 2) mean uv, (B, N, 3) mean colour and (B, N)
    valid, N the most texels a row covers (the other rows padded; a row without a valid
    sample keeps one padding sample, as the graph needs L >= 1)."""
    from handtex.texture_fill import texel_means

    rows = [
        texel_means(u[v], np.concatenate([u, c], 1)[v], side)[1]  # (N, 5): mean uv and rgb
        for u, c, v in zip(uv, rgb, valid, strict=True)
    ]
    n = max(1, max(len(r) for r in rows))
    out = np.zeros((len(rows), n, 5))
    out[..., :2] = 0.5
    keep = np.zeros((len(rows), n), bool)
    for i, r in enumerate(rows):
        out[i, : len(r)], keep[i, : len(r)] = r, True
    return out[..., :2], out[..., 2:], keep


def token_feed(
    uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray, side: int
) -> dict[str, np.ndarray]:
    """The samples' part of the feed as the service gives it: merged per texel at `side`
    (`merge_samples`; 0: the samples themselves).

    Why merge: the transformer's attention integrates over the UV square, and merging keeps
    every covered region with a denoised colour, where a random subsample of as many tokens
    drops regions. The 3000 samples `/reconstruct` takes from a real photo give a median of
    1345 tokens at side 112 (dev photos with their boxes). The fills read every sample.
    Measured for the shipped graph (its `handtex.token_side`, models/MODEL_CARD.md):
    bench/results/texture_real_tokens_renders.md and texture_real_tokens.md."""
    if side:
        uv, rgb, valid = merge_samples(uv, rgb, valid, side)
    return sample_feed(uv, rgb, valid)


def sample_feed(uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """The samples' part of a completer's feed (SAMPLE_INPUTS, in the graph's dtypes)."""
    return {
        "uv": np.ascontiguousarray(uv, np.float32),
        "rgb": np.ascontiguousarray(rgb, np.float32),
        "valid": np.ascontiguousarray(valid, np.bool_),
    }


def fill_feed(
    names: Iterable[str],
    uv: np.ndarray,
    rgb: np.ndarray,
    valid: np.ndarray,
    size: int,
    surface: Callable[[], SurfaceGraph],
    steps: SurfaceSteps | None = None,
) -> dict[str, np.ndarray]:
    """The fills' part of `completer_feed` (empty for a graph that declares none): the numpy
    work, which the service does while the graph's first part runs (`handtex.runtime.models`).
    `steps`: how the surface fill is made (None: the defaults of its input's name)."""
    names = set(names)
    feed = {}
    if COMPLETER_FILL_INPUT in names:
        feed[COMPLETER_FILL_INPUT] = completer_fills(uv, rgb, valid, size)
    for name in SURFACE_INPUTS:
        if name in names:
            made = steps or SurfaceSteps.of_graph(name)
            feed[name] = surface_fills(uv, rgb, valid, surface(), made)
    return feed
