"""The torch hand layer: LBS functions and the `HandLayer` module."""

from training.hand.layer import HandLayer, HandOutput

__all__ = ["HandLayer", "HandOutput"]
