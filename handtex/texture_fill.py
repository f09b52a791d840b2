"""Classical fills of a sparse UV texture (numpy): what a learned texture prior must beat.

Each takes the given texels as flat ids (N,) with colours (N, 3) on a T x T texture and the
(T, T) bool UV-layout mask, and returns a (T, T, 3) float32 texture, 0 outside the mask:
- `pull_push`: Gortler et al.'s pull-push (normalised convolution on a 2 x 2 box pyramid,
  bilinear push), the numpy twin of `training.texture.fill.pull_push` (the completer's
  residual mode starts from it; a test asserts they agree);
- `navier_stokes`: OpenCV's Navier-Stokes inpainting (`cv2.INPAINT_NS`) of the sparse map.
`training.texture.baselines` has the mean colour, nearest and Telea fills.
UV convention: `handtex.uv` (row 0 at v = 1); flat id = row * T + col.
"""

from __future__ import annotations

import numpy as np

INPAINT_RADIUS = 3  # pixels, as `training.texture.baselines.inpaint`
LEVELS = 5


def sparse_map(index: np.ndarray, rgb: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, T, 3) colour sums and (T, T) counts of the given texels."""
    index = np.asarray(index, np.int64)
    colour = np.zeros((size * size, 3), np.float64)
    for c in range(3):
        colour[:, c] = np.bincount(index, np.asarray(rgb, np.float64)[:, c], size * size)
    count = np.bincount(index, minlength=size * size).astype(np.float64)
    return colour.reshape(size, size, 3), count.reshape(size, size)


def _box2(a: np.ndarray) -> np.ndarray:
    """2 x 2 box sum of (H, W, ...) with even H, W."""
    h, w = a.shape[:2]
    return a.reshape(h // 2, 2, w // 2, 2, *a.shape[2:]).sum((1, 3))


def _upsample2(a: np.ndarray) -> np.ndarray:
    """Bilinear x2 of (h, w, C), half-pixel centres and edges replicated (torch's
    `interpolate(mode="bilinear", align_corners=False)`)."""
    h, w = a.shape[:2]

    def axis(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = (np.arange(2 * n) + 0.5) / 2.0 - 0.5
        x = np.clip(x, 0.0, None)
        lo = np.minimum(np.floor(x).astype(np.int64), n - 1)
        hi = np.minimum(lo + 1, n - 1)
        return lo, hi, (x - lo)

    r0, r1, fr = axis(h)
    c0, c1, fc = axis(w)
    rows = a[r0] * (1 - fr)[:, None, None] + a[r1] * fr[:, None, None]
    return rows[:, c0] * (1 - fc)[None, :, None] + rows[:, c1] * fc[None, :, None]


def pull_push(
    index: np.ndarray, rgb: np.ndarray, mask: np.ndarray, empty: np.ndarray | float | None = None
) -> np.ndarray:
    """Pull-push fill (module docstring); `empty` (default: the mean given colour) where no
    level sees anything."""
    size = mask.shape[0]
    colour, count = sparse_map(index, rgb, size)
    if empty is None:
        empty = np.asarray(rgb, np.float64).mean(0) if len(rgb) else 0.0
    sums, counts = [colour], [count[..., None]]
    for _ in range(LEVELS):
        sums.append(_box2(sums[-1]))
        counts.append(_box2(counts[-1]))
    weights = [np.minimum(c, 1.0) for c in counts]
    value = weights[-1] * sums[-1] / np.maximum(counts[-1], 1e-6) + (1 - weights[-1]) * empty
    for level in range(LEVELS - 1, -1, -1):
        own = sums[level] / np.maximum(counts[level], 1e-6)
        value = weights[level] * own + (1 - weights[level]) * _upsample2(value)
    return (value * mask[..., None]).astype(np.float32)


def navier_stokes(
    index: np.ndarray, rgb: np.ndarray, mask: np.ndarray, radius: int = INPAINT_RADIUS
) -> np.ndarray:
    """OpenCV Navier-Stokes inpainting of the sparse map (every unsampled texel a hole);
    given texels keep their exact colours."""
    import cv2

    size = mask.shape[0]
    colour, count = sparse_map(index, rgb, size)
    hit = count > 0
    sparse = np.where(hit[..., None], colour / np.maximum(count, 1)[..., None], 0.0)
    image = (np.clip(sparse, 0, 1) * 255).round().astype(np.uint8)
    out = cv2.inpaint(image, (~hit).astype(np.uint8), radius, cv2.INPAINT_NS)
    out = out.astype(np.float32) / 255.0
    out[hit] = sparse[hit]
    return out * mask[..., None]


def texel_means(uv: np.ndarray, rgb: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Samples uv (L, 2), rgb (L, 3) -> the flat ids (N,) of the texels they fall in and
    each texel's mean colour (N, 3); `rgb` may be any per-sample values (L, C) (the
    completer's tokens average their uv too, `handtex.completer_inputs.merge_samples`)."""
    from handtex.uv import uv_to_index

    flat = uv_to_index(uv, size)
    count = np.bincount(flat, minlength=size * size)
    index = np.flatnonzero(count)
    rgb = np.asarray(rgb, np.float64)
    means = np.stack(
        [np.bincount(flat, rgb[:, c], size * size)[index] for c in range(rgb.shape[1])], -1
    )
    return index, (means / count[index, None]).astype(np.float32)


def nearest_with_distance(index: np.ndarray, rgb: np.ndarray, size: int) -> np.ndarray:
    """(4, T, T) float32: the colour of each texel's nearest given texel and the distance to
    it in texels, by OpenCV's labelled distance transform (Euclidean through a 5 x 5 mask:
    the distance is within a texel plus 2% of the exact one, and ties or near-ties may pick
    another texel about as near; `tests/test_texture_fill.py`). No
    given texel: grey 0.5 at distance T everywhere. The completer's residual mode
    (`training.texture.completer`, `fill: nearest`) takes this as its `fill` input."""
    import cv2

    out = np.empty((4, size, size), np.float32)
    if len(index) == 0:
        out[:3], out[3] = 0.5, float(size)
        return out
    src = np.ones(size * size, np.uint8)
    src[index] = 0
    dist, labels = cv2.distanceTransformWithLabels(
        src.reshape(size, size),
        cv2.DIST_L2,
        cv2.DIST_MASK_PRECISE,
        labelType=cv2.DIST_LABEL_PIXEL,
    )
    # DIST_LABEL_PIXEL numbers the zero pixels 1..N in raster order, the order of `index`
    # sorted; texel_means' ids are sorted already.
    order = np.argsort(index, kind="stable")
    planes = np.ascontiguousarray(np.asarray(rgb, np.float32)[order].T)  # (3, N)
    nearest = labels.reshape(-1) - 1
    for c in range(3):  # plane by plane into `out`: a quarter of one (L, 3) gather's time
        np.take(planes[c], nearest, out=out[c].reshape(-1))
    out[3] = dist
    return out


def completer_fill(uv: np.ndarray, rgb: np.ndarray, size: int) -> np.ndarray:
    """The `fill` input of a residual completer for samples uv (L, 2), rgb (L, 3): (4, T, T)
    nearest colour and distance (`nearest_with_distance`) of their texel means."""
    index, means = texel_means(uv, rgb, size)
    return nearest_with_distance(index, means, size)


COMPLETER_FILL_INPUT = "fill"  # the ONNX input name of a residual completer's fill


def completer_fills(uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray, size: int) -> np.ndarray:
    """(B, 4, T, T) `completer_fill` of each row's valid samples: uv (B, L, 2), rgb (B, L, 3),
    valid (B, L) bool; what the service feeds a residual completer's `fill` input."""
    return np.stack(
        [completer_fill(u[v], c[v], size) for u, c, v in zip(uv, rgb, valid, strict=True)]
    )
