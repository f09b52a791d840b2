"""Datasets: the synthetic hand engine and loaders for real data users bring.

Every source yields `HandSample`s (numpy, crop convention of `handtex.camera`).
"""

from training.data.sample import HandSample

__all__ = ["HandSample"]
