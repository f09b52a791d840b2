"""Pick numpy or torch for an array, so small formulas are written once for both.

Camera, crop and mirroring maths is used by the torch-free service (numpy) and by
training (torch, with autograd). Functions written against `namespace(x)` serve
both without importing torch here: torch is returned only for a tensor the
caller already made, i.e. when torch is already imported.
"""

from __future__ import annotations

import sys
from types import ModuleType

import numpy as np


def is_tensor(x: object) -> bool:
    return type(x).__module__.startswith("torch")


def namespace(*arrays: object) -> ModuleType:
    """`torch` if any argument is a torch tensor, else `numpy`."""
    if any(is_tensor(a) for a in arrays):
        return sys.modules["torch"]
    return np


def asarray_like(value: object, like: object):
    """`value` as an array of the same library, dtype and device as `like`."""
    if is_tensor(like):
        torch = sys.modules["torch"]
        return torch.as_tensor(value, dtype=like.dtype, device=like.device)
    return np.asarray(value, dtype=np.asarray(like).dtype)
