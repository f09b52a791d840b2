"""Weak texture supervision (paper sec. 3.1): L = ||M (T_hat - T*)||_1 + lambda_freq L_Fourier,
L_Fourier = || |F(T_hat M)| - |F(T* M)| ||_1, F the 2D DFT of each channel.

Normalisation (the paper gives none): the L1 term is the mean over observed texels and
channels, per texture, then over the batch, so a sparse sample set weighs as much as a dense
one; the DFT is orthonormal (`norm="ortho"`, Parseval: spectrum energy = image energy) and
its term is the mean over frequency bins. `rfft2` keeps half the spectrum of a real image,
which holds all of it (the other half is its conjugate mirror).
Shapes: pred/target (B, 3, H, W), mask (B, 1, H, W) in {0, 1}.
"""

from __future__ import annotations

import torch
from torch import Tensor


def masked_l1(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean |pred - target| over observed texels and channels, per texture, batch-averaged."""
    mask = mask.to(pred.dtype)
    per = (mask * (pred - target).abs()).sum((1, 2, 3))
    count = (mask.sum((1, 2, 3)) * pred.shape[1]).clamp_min(1.0)
    return (per / count).mean()


def fourier_loss(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean L1 between orthonormal DFT magnitudes of the masked maps (per channel)."""
    mask = mask.to(pred.dtype)
    a = torch.fft.rfft2(pred * mask, norm="ortho").abs()
    b = torch.fft.rfft2(target * mask, norm="ortho").abs()
    return (a - b).abs().mean()


def weak_loss(pred: Tensor, target: Tensor, mask: Tensor, lambda_freq: float) -> dict[str, Tensor]:
    """The warm-up objective. Returns {"loss", "l1", "fourier"} (scalars)."""
    l1 = masked_l1(pred, target, mask)
    freq = fourier_loss(pred, target, mask)
    return {"loss": l1 + lambda_freq * freq, "l1": l1, "fourier": freq}
