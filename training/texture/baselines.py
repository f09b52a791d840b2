"""Non-learned texture fills the benchmark compares the completer against (numpy).

All take the samples as texel ids (N,) and colours (N, 3) on an S x S texture and the (S, S)
valid-texel mask, and return an (S, S, 3) float32 texture (0 outside the mask):
- `mean_texture`: the average training texture (ignores the samples).
- `mean_color`: every valid texel gets the samples' mean colour.
- `nearest`: every valid texel gets the colour of the nearest sampled texel (UV distance).
- `inpaint`: OpenCV's Telea fast-marching inpainting (`cv2.INPAINT_TELEA`) of the sparse map,
  with every unsampled texel as the hole; OpenCV comes with the `train` extra
  (opencv-python-headless) and is imported only here.
Sampled texels keep their sample colour in `nearest` and `inpaint`.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

INPAINT_RADIUS = 3  # pixels; OpenCV's usual choice, larger blurs more


def _sparse(index: np.ndarray, rgb: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    flat = np.zeros((size * size, 3), np.float32)
    hit = np.zeros(size * size, bool)
    flat[index], hit[index] = rgb, True
    return flat.reshape(size, size, 3), hit.reshape(size, size)


def mean_texture(textures: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N, S, S, 3) training textures -> their mean (S, S, 3), 0 outside the mask."""
    mean = (
        np.asarray(textures, np.float64).mean(0)
        if textures.dtype != np.uint8
        else (textures.astype(np.float64).mean(0) / 255.0)
    )
    return (mean * mask[..., None]).astype(np.float32)


def mean_color(index: np.ndarray, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.zeros((*mask.shape, 3), np.float32)
    out[mask] = np.asarray(rgb, np.float64).mean(0)
    return out


def nearest(index: np.ndarray, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    sparse, hit = _sparse(index, rgb, mask.shape[0])
    _, (rows, cols) = distance_transform_edt(~hit, return_indices=True)
    return sparse[rows, cols] * mask[..., None]


def inpaint(
    index: np.ndarray, rgb: np.ndarray, mask: np.ndarray, radius: int = INPAINT_RADIUS
) -> np.ndarray:
    import cv2

    sparse, hit = _sparse(index, rgb, mask.shape[0])
    image = (np.clip(sparse, 0, 1) * 255).round().astype(np.uint8)
    holes = (~hit).astype(np.uint8)
    out = cv2.inpaint(image, holes, radius, cv2.INPAINT_TELEA).astype(np.float32) / 255.0
    out[hit] = sparse[hit]  # exact samples, not their uint8 rounding
    return out * mask[..., None]
