"""The texture completer (paper sec. 3.1) and its weakly supervised warm-up.

`TextureCompleter` maps a padded set of UV-RGB samples (uv (B, L, 2), rgb (B, L, 3),
valid (B, L) bool) to a (B, 3, 224, 224) texture in [0, 1]; `losses` holds the weak
supervision (masked L1 + FFT-magnitude L1), `samples` the warm-up sample sets and their
collation, `baselines` the non-learned fills the benchmark compares against.
UV convention as in `handtex.uv`: u right, v up, texture row = (1 - v) * H.
"""

from training.texture.completer import CompleterConfig, TextureCompleter
from training.texture.fourier import FourierFeatures
from training.texture.losses import fourier_loss, masked_l1, weak_loss

__all__ = [
    "CompleterConfig",
    "FourierFeatures",
    "TextureCompleter",
    "fourier_loss",
    "masked_l1",
    "weak_loss",
]
