"""Reader for the HTML hand texture model (Qian et al., ECCV 2020): a PCA model in `model.pkl`.

The paper's warm-up samples textures from HTML; users who hold its licence can use it
instead of the procedural `training.synth.skin` model. HTML textures live in *HTML's UV
layout of MANO's mesh* (`uvs_right.pkl`: `verts_uvs`, `faces_uvs`), so they only apply to
a MANO-based asset built with those UVs (`python -m handtex.assets build-mano` with HTML's
UV file); they mean nothing on the Anny asset's layout.

File layout, verified against HTML's release code (`utils/HTML_numpy.py`, `utils/HTML.py`,
read in public repositories that vendor it):
- `mean`: (D,) texel values in 0..255; `basis`: (D, K) with K = 101 components
  (a comment in the release gives D = 618990); texture vector = mean + basis @ alpha,
  divided by 255 gives RGB in [0, 1] (the release writes it with OpenCV after `[..., ::-1]`,
  so channel 0 is R).
- `index_map`: (D,) indices into a flat 1024 * 1024 * 3 vector whose layout is
  (channel, column, row): the release does `img1d.reshape(3, 1024, 1024).transpose(2, 1, 0)`
  to get an (H, W, 3) image, i.e. image[row, col, c] = flat[c * 1024**2 + col * 1024 + row].
- The image is used as a PyTorch3D `TexturesUV` map, whose row 0 is v = 1: the same
  convention as `handtex.uv`.
Assumed, not verified: that alpha ~ N(0, 1) per component is the model's prior (the release
demo sets alpha entries in [-1, 3] and a vendoring script draws 2 * N(0, 1); whether the
basis is scaled by each component's standard deviation is not stated), hence `scale`.
A `basis` stored transposed, (K, D), is accepted too.

Resampling to the training size (224) is an area average over the 1024 texels, normalised
by how much of each output texel the valid texels cover; an output texel is valid when at
least half of it is covered. Because resampling is linear, it is applied once to the mean
and the basis at load time, and a sample costs one (M, K) @ (K,) product.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from scipy import sparse

from handtex.assets.safe_pickle import safe_load
from training.synth.skin import SkinTexture, matmul_rows

__all__ = ["HTML_RESOLUTION", "HTMLTextureModel", "area_weights", "html_index_to_texel"]

log = logging.getLogger(__name__)

HTML_RESOLUTION = 1024
HTML_VALUE_SCALE = 255.0


def html_index_to_texel(index_map: np.ndarray, resolution: int = HTML_RESOLUTION) -> tuple:
    """Flat HTML indices (D,) -> (row, col, channel) arrays, each (D,), per the release layout."""
    index_map = np.asarray(index_map, dtype=np.int64)
    plane = resolution * resolution
    channel, rest = np.divmod(index_map, plane)
    col, row = np.divmod(rest, resolution)
    return row, col, channel


def area_weights(src: int, dst: int) -> np.ndarray:
    """(dst, src) box-filter weights: row i averages the source texels under dst texel i."""
    edges = np.arange(dst + 1) * (src / dst)
    lo = np.maximum(edges[:-1, None], np.arange(src)[None])
    hi = np.minimum(edges[1:, None], np.arange(src)[None] + 1.0)
    return np.clip(hi - lo, 0.0, None) / (src / dst)


class HTMLTextureModel:
    """HTML PCA texture model, resampled to `size` (HTML's own UV layout, see module docstring).

    Args:
        path: HTML `model.pkl` (`model_sr` or `model_wosr`), opened with the safe unpickler.
        size: output texture side (224 for the completer).
        value_scale: what the stored values are divided by (255 in the release files).
    """

    def __init__(
        self, path: str | Path, size: int = 224, value_scale: float = HTML_VALUE_SCALE
    ) -> None:
        data = safe_load(path)
        mean, basis, index_map = _validated(data, Path(path))
        self.size = size
        self.path = Path(path)
        row, col, channel = html_index_to_texel(index_map)
        # Each source texel spreads over at most 2 x 2 output texels: a sparse operator.
        wr = area_weights(HTML_RESOLUTION, size)  # (size, 1024)
        taps = np.argsort(-wr, axis=0)[:2].T  # (1024, 2) the two output rows/cols touched
        tap_w = np.take_along_axis(wr.T, taps, axis=1)  # (1024, 2)
        out_r = taps[row][:, :, None]
        out_c = taps[col][:, None, :]
        weight = (tap_w[row][:, :, None] * tap_w[col][:, None, :]).reshape(len(row), 4)
        out = ((out_r * size + out_c) * 3 + channel[:, None, None]).reshape(len(row), 4)
        src = np.repeat(np.arange(len(row)), 4)
        keep = weight.ravel() > 0
        op = sparse.csr_matrix(
            (weight.ravel()[keep], (out.ravel()[keep], src[keep])),
            shape=(size * size * 3, len(row)),
        )
        # Coverage of each output texel (area fraction under valid source texels), per channel.
        coverage = np.asarray(op.sum(axis=1)).reshape(size, size, 3)
        self.mask = (coverage >= 0.5).all(axis=-1)
        valid = np.flatnonzero(np.repeat(self.mask.ravel(), 3))
        op = sparse.diags(1.0 / np.maximum(coverage.ravel()[valid], 1e-12)) @ op[valid]
        self._valid = valid
        self._mean = (op @ mean.astype(np.float64) / value_scale).astype(np.float32)
        # Column blocks bound the float64 temporaries (the released basis is ~620k x 101).
        self._basis = np.empty((len(valid), basis.shape[1]), dtype=np.float32)
        for k in range(0, basis.shape[1], 16):
            block = np.asarray(basis[:, k : k + 16], dtype=np.float64)
            self._basis[:, k : k + 16] = op @ block / value_scale
        log.info(
            "HTML texture model %s: %d components, %d of %d texels valid at %d^2",
            self.path.name,
            self.num_components,
            int(self.mask.sum()),
            size * size,
            size,
        )

    @property
    def num_components(self) -> int:
        return int(self._basis.shape[1])

    def decode(self, alpha: np.ndarray) -> np.ndarray:
        """PCA coefficients (k,) with k <= K (missing ones 0) -> (size, size, 3) float32 in [0, 1].

        Texels outside `mask` are 0.
        """
        alpha = np.asarray(alpha, dtype=np.float32).ravel()
        if alpha.size > self.num_components:
            raise ValueError(
                f"{alpha.size} coefficients for a {self.num_components}-component model"
            )
        values = self._mean + matmul_rows(self._basis[:, : alpha.size], alpha[:, None])[:, 0]
        flat = np.zeros(self.size * self.size * 3, dtype=np.float32)
        flat[self._valid] = np.clip(values, 0.0, 1.0)
        return flat.reshape(self.size, self.size, 3)

    def sample(
        self, rng: np.random.Generator, n_components: int | None = None, scale: float = 1.0
    ) -> SkinTexture:
        """Draw alpha ~ N(0, scale^2) for the first `n_components` (default all), decode it.

        Returns:
            SkinTexture: texture (size, size, 3) float32, mask (size, size) bool, params with
            source, alpha.
        """
        k = self.num_components if n_components is None else int(n_components)
        if not 0 <= k <= self.num_components:
            raise ValueError(f"n_components must be in [0, {self.num_components}], got {k}")
        alpha = rng.standard_normal(k) * scale
        params: dict[str, Any] = {"source": "html", "alpha": alpha.tolist(), "scale": scale}
        return SkinTexture(texture=self.decode(alpha), mask=self.mask.copy(), params=params)


def _validated(data: dict, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """mean (D,), basis (D, K), index_map (D,) from a loaded `model.pkl`, or ValueError."""
    missing = {"mean", "basis", "index_map"} - set(data)
    if missing:
        raise ValueError(
            f"{path}: not an HTML texture model, missing {sorted(missing)} (keys: {sorted(data)})"
        )
    mean = np.asarray(data["mean"]).ravel()
    index_map = np.asarray(data["index_map"]).ravel()
    basis = np.asarray(data["basis"])
    d = mean.size
    if basis.ndim != 2 or d not in basis.shape:
        raise ValueError(f"{path}: basis {basis.shape} does not match mean ({d},)")
    if basis.shape[0] != d:  # stored (K, D)
        basis = basis.T
    if index_map.size != d:
        raise ValueError(f"{path}: index_map ({index_map.size},) does not match mean ({d},)")
    if not np.issubdtype(index_map.dtype, np.integer):
        raise ValueError(f"{path}: index_map must be integers, got {index_map.dtype}")
    limit = 3 * HTML_RESOLUTION**2
    if d and (index_map.min() < 0 or index_map.max() >= limit):
        raise ValueError(f"{path}: index_map outside the 3 x 1024 x 1024 layout")
    if np.unique(index_map).size != d:
        raise ValueError(f"{path}: index_map has repeated entries")
    return mean, basis, index_map
