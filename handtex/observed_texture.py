"""The texels a photo shows, kept in a completed texture: seen where seen, completed elsewhere.

The texture completer predicts a whole UV texture from a subsample of the visible pixels; its
output is smooth and does not reproduce the samples exactly. What the photo shows should not
be replaced by a guess, so the returned texture is

    texture = c * observed + (1 - c) * completed

where `observed` is the mean colour of the visible pixels that fall in each texel, and in
the small gaps between such texels their neighbours' (normalised convolution: a
Gaussian-blurred sum of colours over a Gaussian-blurred count), and the confidence `c` in
[0, 1] is 1 where the photo covers the texture densely, falls to 0 within a few texels of
where it stops (a blend at the border of what was seen, no seam), and is 0 where nothing
was seen. UV convention: `handtex.uv`
(u right, v up, row 0 at v = 1).
"""

from __future__ import annotations

import numpy as np

from handtex.uv import uv_to_index

FILL_SIGMA = 1.0  # texels: the gap between splats that is filled from neighbours
DENSE_FRACTION = 0.5  # a neighbourhood with this share of texels hit counts as fully seen


def splat_texels(uv: np.ndarray, rgb: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Sum of colours and number of samples per texel.

    Args:
        uv: (L, 2) in [0, 1]^2, v up. rgb: (L, 3). size: texture side T.
    Returns:
        colour_sum (T, T, 3) float32, count (T, T) float32.
    """
    flat = uv_to_index(uv, size)
    count = np.bincount(flat, minlength=size * size).astype(np.float32)
    rgb = np.asarray(rgb, np.float64)
    colour = np.empty((size * size, 3), np.float32)
    for c in range(3):
        colour[:, c] = np.bincount(flat, rgb[:, c], size * size)
    return colour.reshape(size, size, 3), count.reshape(size, size)


def observed_texture(
    uv: np.ndarray, rgb: np.ndarray, size: int, sigma: float = FILL_SIGMA
) -> tuple[np.ndarray, np.ndarray]:
    """The photo's texture and its confidence (module docstring).

    Args:
        uv: (L, 2) visible pixels' UVs, rgb: (L, 3) their colours. size: T.
    Returns:
        observed (T, T, 3) colours (0 where nothing is near), confidence (T, T) in [0, 1].
    """
    if len(uv) == 0:
        return np.zeros((size, size, 3), np.float32), np.zeros((size, size), np.float32)
    colour, count = splat_texels(uv, rgb, size)
    hit = count > 0

    def blur(a: np.ndarray) -> np.ndarray:  # Gaussian, edges replicated (cv2: 20x scipy's)
        import cv2

        out = cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        return out.reshape(a.shape)

    # A texel with samples keeps their mean (the photo's detail); a gap between splats takes
    # its neighbours' (normalised convolution).
    blurred = blur(colour)
    weight = blur(count)
    # Where no sample is within reach (weight ~ 0) the texel stays 0; elsewhere it is the
    # texel's own mean, or for a gap its neighbours' blurred sum over their blurred count
    # (in place: this runs on every /reconstruct).
    # The hit texels are a few thousand of T^2: written by index, not by a full-size mask.
    texels = np.flatnonzero(hit)
    observed = blurred.reshape(-1, 3)
    observed[texels] = colour.reshape(-1, 3)[texels]
    divisor = weight.reshape(-1).copy()
    divisor[texels] = count.reshape(-1)[texels]
    divisor[divisor < 1e-9] = np.inf
    observed /= divisor[:, None]
    observed = observed.reshape(colour.shape)
    density = blur(hit.astype(np.float32))
    confidence = np.clip(density / DENSE_FRACTION, 0.0, 1.0)
    return observed, confidence


def keep_observed(
    completed: np.ndarray, uv: np.ndarray, rgb: np.ndarray, uv_mask: np.ndarray | None = None
) -> np.ndarray:
    """`completed` (T, T, 3) with the texels the samples show put back (module docstring).

    Args:
        uv, rgb: (L, 2) and (L, 3) every visible pixel (not a subsample: density matters).
        uv_mask: (T, T) bool, texels inside the UV layout; outside it the completer's output
            is kept (there is no surface there to have been seen).
    """
    observed, confidence = observed_texture(uv, rgb, completed.shape[0])
    return blend_observed(completed, observed, confidence, uv_mask)


def blend_observed(
    completed: np.ndarray,
    observed: np.ndarray,
    confidence: np.ndarray,
    uv_mask: np.ndarray | None = None,
) -> np.ndarray:
    """`keep_observed` given `observed_texture`'s (observed, confidence), which do not depend
    on the completer: the service computes them while the completer runs."""
    if uv_mask is not None:
        confidence = confidence * uv_mask
    # c * observed + (1 - c) * completed, as completed + c * (observed - completed): two
    # temporaries fewer (exactly `completed` where c = 0).
    out = np.subtract(observed, completed, dtype=np.result_type(observed, completed))
    out *= confidence[..., None]
    out += completed
    return out
