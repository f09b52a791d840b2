"""Random Fourier features of UV coordinates (Tancik et al. 2020), the completer's gamma(.).

gamma(c) = [sin(2 pi B c), cos(2 pi B c)] with a fixed Gaussian B ~ N(0, sigma^2), shape
(D'/2, 2). B is a buffer, not a parameter: it is drawn once from `seed`, saved in the
state dict (so a checkpoint reproduces its encoding exactly) and never trained.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class FourierFeatures(nn.Module):
    """UV (..., 2) -> (..., dim) random Fourier features.

    Args:
        dim: output width D' (even).
        sigma: standard deviation of the frequencies, in cycles per unit UV; larger resolves
            finer detail, too large aliases (Tancik et al.: the main knob).
        seed: seed of B, independent of the global torch RNG.
    """

    def __init__(self, dim: int, sigma: float = 10.0, seed: int = 0) -> None:
        super().__init__()
        if dim % 2:
            raise ValueError(f"Fourier feature width must be even, got {dim}")
        gen = torch.Generator().manual_seed(seed)
        self.register_buffer("B", torch.randn(dim // 2, 2, generator=gen) * sigma)
        self.dim = dim

    def forward(self, uv: Tensor) -> Tensor:
        proj = (2.0 * math.pi) * uv @ self.B.T
        return torch.cat([proj.sin(), proj.cos()], dim=-1)
