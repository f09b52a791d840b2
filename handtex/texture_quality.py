"""Two defects of a completed UV texture that a photo's texels expose (numpy).

- `border_jump`: where the photo stops, the completed texture should go on in the same
  skin. For every completed texel within `ring` texels of the seen region, the mean
  absolute difference (0-255 levels, over channels) between it and its nearest seen texel,
  averaged: 0 for a texture that continues the seen colours, the size of the step for one
  with a seam.
- `off_skin_share`: background in the texture (the photo's colours where the fitted mesh
  overhangs the hand). The hand's skin reference is the median chromaticity (r, g) =
  (R, G) / (R + G + B) of its own samples; a texel is off-skin when its chromaticity is
  more than `OFF_SKIN_CHROMA` from it (lighting and shadows scale R, G and B together and
  move chromaticity little; a blue or green fridge moves it far). A step towards green or
  blue (less red than green, relative to the hand: r - g falls) counts twice
  (`TOWARDS_GREEN`): skin of every tone has R > G > B, and a pale grey-green background
  (dirt, a wall, a sleeve) sits that way from pale skin, within the plain distance; a step
  along the skin's own red-yellow direction (tone, blood, warm light) counts once. Texels
  darker than `DARK` (R + G + B, 0-3) are not judged: their chromaticity is noise.
Textures are (T, T, 3) floats in [0, 1]; masks (T, T) bool; UV convention `handtex.uv`.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

OFF_SKIN_CHROMA = 0.08  # skin of one hand spreads about 0.02-0.04 here (real dev photos)
# The factor a chromaticity step towards green / blue counts (module docstring), chosen on
# renders by their true hand masks (models/MODEL_CARD.md: from 1 to 2 the off-hand share
# of the kept samples fell from 1.06% to 0.65%, the hand's samples dropped rose from 2.0%
# to 4.7%; `python -m bench texture-real --renders 40` reports the default's).
TOWARDS_GREEN = 2.0
DARK = 0.15


def border_jump(texture: np.ndarray, seen: np.ndarray, mask: np.ndarray, ring: int = 3) -> float:
    """Mean colour step (0-255) from each completed texel within `ring` of the seen region
    to its nearest seen texel (module docstring); NaN when there is no such texel."""
    seen = seen & mask
    if not seen.any():
        return float("nan")
    dist, (rows, cols) = distance_transform_edt(~seen, return_indices=True)
    border = mask & ~seen & (dist <= ring)
    if not border.any():
        return float("nan")
    near = texture[rows[border], cols[border]]
    return float(np.abs(texture[border] - near).mean() * 255.0)


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 2) (R, G) / (R + G + B)."""
    total = np.maximum(rgb.sum(-1, keepdims=True), 1e-6)
    return rgb[..., :2] / total


def skin_reference(rgb: np.ndarray) -> np.ndarray:
    """(2,) median chromaticity of a hand's samples (N, 3) bright enough to judge."""
    bright = rgb[rgb.sum(-1) > DARK]
    return np.median(chromaticity(bright if len(bright) else rgb), 0)


def off_skin(rgb: np.ndarray, reference: np.ndarray, limit: float = OFF_SKIN_CHROMA) -> np.ndarray:
    """(..., 3) colours -> (...) bool, far from the skin `reference` chromaticity (the
    distance of the module docstring: a step towards green counts `TOWARDS_GREEN` times)."""
    step = chromaticity(rgb) - reference
    # the component along (1, -1) / sqrt(2), negative when r - g falls: scaled up
    greener = np.minimum(step[..., 0] - step[..., 1], 0.0) / np.sqrt(2.0)
    distance2 = (step**2).sum(-1) + (TOWARDS_GREEN**2 - 1.0) * greener**2
    return (distance2 > limit**2) & (rgb.sum(-1) > DARK)


def off_skin_share(
    texture: np.ndarray, region: np.ndarray, samples: np.ndarray, limit: float = OFF_SKIN_CHROMA
) -> float:
    """Share of the texels of `region` whose colour is off the skin of `samples` (N, 3)."""
    if not region.any():
        return float("nan")
    return float(off_skin(texture[region], skin_reference(samples), limit).mean())


def skin_samples(rgb: np.ndarray, limit: float = OFF_SKIN_CHROMA) -> np.ndarray:
    """(L,) bool: which of a hand's samples (L, 3) are on its skin (not `off_skin` of the
    samples' own `skin_reference`). The service drops the others before completing and
    keeping texels: background where the fitted mesh overhangs the hand (issue 23)."""
    if len(rgb) == 0:
        return np.ones(0, bool)
    return ~off_skin(np.asarray(rgb), skin_reference(np.asarray(rgb)), limit)
