"""Pull-push fill of sparse UV samples inside the completer graph (torch, ONNX-exportable).

The completer's residual mode (`CompleterConfig.fill = "pullpush"`) starts from a classical
fill of the samples and learns a correction, so its output is the fill wherever the
correction is zero (it is initialised so). The fill is Gortler et al.'s pull-push
(normalised convolution on a box pyramid): the samples are splatted into a T x T grid of
colour sums and counts, both are 2 x 2 box-summed level by level down to 7 x 7 (pull), then
from the coarsest level up each texel keeps its own mean where its count is >= 1 and blends
towards the bilinearly upsampled coarser level where it is lower (push). Texels no sample
reaches at any level get `empty` (0: the mean colour in the normalised space the completer
fills in). `handtex.texture_fill.pull_push` is the numpy twin the benchmark runs, and a test
asserts the two agree.

UV convention: `handtex.uv` (u right, v up, row 0 at v = 1). Shapes in each docstring.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

LEVELS = 5  # 224 -> 7, the completer's query grid


def splat(uv: Tensor, rgb: Tensor, valid: Tensor, size: int) -> tuple[Tensor, Tensor]:
    """Colour sums (B, C, T, T) and counts (B, 1, T, T) of the valid samples per texel.

    uv (B, L, 2) in [0, 1]^2, rgb (B, L, C), valid (B, L) bool."""
    b, _, c = rgb.shape
    col = (uv[..., 0] * size).floor().clamp(0, size - 1)
    row = ((1.0 - uv[..., 1]) * size).floor().clamp(0, size - 1)
    index = (row * size + col).long()  # (B, L)
    w = valid.to(rgb.dtype)
    values = torch.cat([rgb * w[..., None], w[..., None]], -1).transpose(1, 2)  # (B, C+1, L)
    flat = values.new_zeros(b, c + 1, size * size)
    flat = flat.scatter_add(2, index[:, None, :].expand(-1, c + 1, -1), values)
    grid = flat.view(b, c + 1, size, size)
    return grid[:, :c], grid[:, c:]


def pull_push(
    colour_sum: Tensor, count: Tensor, levels: int = LEVELS, empty: float = 0.0
) -> tuple[Tensor, list[Tensor]]:
    """Pull-push fill (module docstring).

    Args:
        colour_sum: (B, C, T, T) sums of sample colours per texel; count: (B, 1, T, T).
        levels: how many 2 x 2 reductions (T must be divisible by 2^levels).
    Returns:
        filled (B, C, T, T), and the weights min(1, count) of every level, finest first
        ((B, 1, T / 2^l, T / 2^l)): how directly each texel was seen at each scale.
    """
    sums, counts = [colour_sum], [count]
    for _ in range(levels):
        sums.append(F.avg_pool2d(sums[-1], 2) * 4.0)
        counts.append(F.avg_pool2d(counts[-1], 2) * 4.0)
    weights = [c.clamp(max=1.0) for c in counts]
    coarse = sums[-1] / counts[-1].clamp(min=1e-6)
    value = weights[-1] * coarse + (1.0 - weights[-1]) * empty
    for level in range(levels - 1, -1, -1):
        up = F.interpolate(value, scale_factor=2.0, mode="bilinear", align_corners=False)
        own = sums[level] / counts[level].clamp(min=1e-6)
        value = weights[level] * own + (1.0 - weights[level]) * up
    return value, weights


def colour_stats(rgb: Tensor, valid: Tensor, eps: float = 0.02) -> tuple[Tensor, Tensor]:
    """Per-hand mean (B, 3) and scale (B, 1) of the valid samples' colours: the mean of the
    three channels' standard deviations, floored at `eps` (a hand of one flat colour, or a
    single sample, would divide by ~0). No valid sample: mean 0.5, scale 0.25."""
    w = valid.to(rgb.dtype)[..., None]  # (B, L, 1)
    n = w.sum(1)  # (B, 1)
    mean = (rgb * w).sum(1) / n.clamp(min=1.0)
    var = (((rgb - mean[:, None]) ** 2) * w).sum(1) / n.clamp(min=1.0)
    scale = var.clamp(min=0.0).sqrt().mean(-1, keepdim=True).clamp(min=eps)
    some = (n > 0).to(rgb.dtype)
    mean = some * mean + (1.0 - some) * 0.5
    scale = some * scale + (1.0 - some) * 0.25
    return mean, scale


GROW_STEPS = 24  # texels: holes up to this far from a sample are grown into, beyond: pull-push


def grow_fill(colour: Tensor, known: Tensor, steps: int = GROW_STEPS) -> tuple[Tensor, Tensor]:
    """Fill outward from the known texels one ring per step: an unknown texel next to known
    ones takes their mean (3 x 3 neighbourhood), and is known from then on (the onion-peel
    order of Telea's fast marching, with a plain mean instead of its weights).

    Args:
        colour: (B, C, T, T), meaningful where known. known: (B, 1, T, T) float in {0, 1}.
    Returns:
        filled (B, C, T, T) (0 where still unknown), known after `steps` (B, 1, T, T), and
        steps (B, 1, T, T): the step at which each texel was filled (0: known at the start,
        steps + 1: not reached), a chessboard distance to the known texels.
    """
    value = colour * known
    reached = known.clone()
    age = (1.0 - known) * float(steps + 1)
    for step in range(1, steps + 1):
        total = F.avg_pool2d(value * reached, 3, 1, 1) * 9.0
        count = F.avg_pool2d(reached, 3, 1, 1) * 9.0
        new = (count > 0.5).to(colour.dtype) * (1.0 - reached)
        value = value + new * total / count.clamp(min=1.0)
        age = age - new * float(steps + 1 - step)
        reached = reached + new
    return value, reached, age
