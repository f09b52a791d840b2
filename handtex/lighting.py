"""De-lighting a photo's texels: low-order spherical-harmonics shading fitted to what is seen.

A photo shows lit skin, colour = albedo x shading. The texture prior completes albedo well
(it learned albedo), and a classical fill of lit texels cannot know that a held-out patch
facing away from the light is darker. So, per hand:

1. `texel_normals`: the posed mesh's normal at every texel (camera frame, unit), by the UV
   layout's texel -> (face, barycentrics) map (`UVSurface`, computed once per layout).
2. `fit_lighting`: grey shading s(n) = B(n) . w, with B the 9 real spherical harmonics of
   order <= 2 (Ramamoorthi and Hanrahan's irradiance model, the usual choice in face and
   hand reconstruction), fitted to the seen texels' luminance by iteratively reweighted
   ridge least squares. The albedo is unknown, so its mean is absorbed in w; the robust
   weights keep nails, creases and dark gaps from bending the light.
3. Complete albedo = colour / s(n) in the prior's own space, then relight: texture =
   albedo x s(n_texel).

Scale convention: w is normalised so that the median shading over the seen texels is 1,
so the albedo is the colour the skin shows under its median light (the absolute light
strength and the albedo's scale cannot be told apart from one photo). The light is grey:
a colour cast stays in the albedo. Shading is clamped to the range seen
(`SHADING_RANGE` percentiles of the seen texels): a texel whose normal faces away from
everything seen gets the nearest seen shading, not an extrapolated harmonic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handtex.mesh import vertex_normals
from handtex.uv import uv_rasterize, uv_to_index

SH_BANDS = 2  # order <= 2: 9 coefficients
# Ridge per band, as a share of the number of texels: the constant term is free, the linear
# term lightly held, the quadratic one more (it can mimic an albedo that varies with the
# normal, as the palm against the back of the hand).
RIDGE = (0.0, 1e-3, 1e-2)
HUBER = 0.05  # luminance residual (0-1) beyond which a texel weighs less
IRLS_STEPS = 4
SHADING_RANGE = (5.0, 95.0)  # percentiles of the seen texels' shading the map is clamped to
MIN_SAMPLES = 50  # fewer seen samples: no lighting is fitted (shading 1 everywhere)
MIN_SHADING = 0.05  # guard against dividing by a shading at or below zero
LUMA = np.array([0.299, 0.587, 0.114])  # Rec. 601 luminance


def sh_basis(normals: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals -> (N, 9) real spherical harmonics, order 0, 1 (y, z, x),
    2 (xy, yz, 3z^2 - 1, xz, x^2 - y^2), with their usual normalising constants."""
    x, y, z = np.asarray(normals, np.float64).T
    return np.stack(
        [
            np.full_like(x, 0.282095),
            0.488603 * y,
            0.488603 * z,
            0.488603 * x,
            1.092548 * x * y,
            1.092548 * y * z,
            0.315392 * (3.0 * z * z - 1.0),
            1.092548 * x * z,
            0.546274 * (x * x - y * y),
        ],
        axis=1,
    )


def _ridge_diagonal(count: int) -> np.ndarray:
    bands = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2])
    return np.asarray(RIDGE)[bands] * count


@dataclass(frozen=True)
class Lighting:
    """Grey spherical-harmonics shading s(n) = clip(B(n) . coefficients, lo, hi).

    Attributes:
        coefficients: (9,) of `sh_basis`, normalised so the seen texels' median is 1.
        lo, hi: the clamp (`SHADING_RANGE` of the seen texels' shading).
        samples: how many samples it was fitted to (0: not fitted, shading 1).
    """

    coefficients: np.ndarray
    lo: float
    hi: float
    samples: int

    @staticmethod
    def flat() -> Lighting:
        """No lighting: shading 1 everywhere (the albedo is the colour)."""
        coefficients = np.zeros(9)
        coefficients[0] = 1.0 / 0.282095
        return Lighting(coefficients, 1.0, 1.0, 0)

    def shading(self, normals: np.ndarray) -> np.ndarray:
        """(..., 3) unit normals -> (...) shading."""
        normals = np.asarray(normals)
        s = sh_basis(normals.reshape(-1, 3)) @ self.coefficients
        return np.clip(s, self.lo, self.hi).reshape(normals.shape[:-1])

    def to_json(self) -> dict:
        return {
            "model": "sh2_grey",
            "coefficients": [round(float(c), 6) for c in self.coefficients],
            "clamp": [round(self.lo, 6), round(self.hi, 6)],
            "samples": self.samples,
        }


def fit_lighting(normals: np.ndarray, rgb: np.ndarray) -> Lighting:
    """Fit `Lighting` to seen texels (module docstring, step 2).

    Args:
        normals: (N, 3) unit camera-frame normals of the seen texels.
        rgb: (N, 3) their colours in [0, 1].
    Returns:
        The fitted lighting, or `Lighting.flat()` when there are fewer than `MIN_SAMPLES`
        texels or the fit gives no positive shading.
    """
    normals = np.asarray(normals, np.float64)
    ok = np.isfinite(normals).all(1) & (np.linalg.norm(normals, axis=1) > 0.5)
    normals, rgb = normals[ok], np.asarray(rgb, np.float64)[ok]
    if len(normals) < MIN_SAMPLES:
        return Lighting.flat()
    basis = sh_basis(normals)
    luma = rgb @ LUMA
    ridge = np.diag(_ridge_diagonal(len(luma)))
    weight = np.ones(len(luma))
    coefficients = np.zeros(9)
    for _ in range(IRLS_STEPS):
        wb = basis * weight[:, None]
        coefficients = np.linalg.solve(basis.T @ wb + ridge, wb.T @ luma)
        residual = np.abs(basis @ coefficients - luma)
        weight = np.minimum(1.0, HUBER / np.maximum(residual, 1e-12))
    shading = basis @ coefficients
    median = float(np.median(shading))
    if not np.isfinite(median) or median <= MIN_SHADING:
        return Lighting.flat()
    coefficients /= median
    lo, hi = np.percentile(shading / median, SHADING_RANGE)
    lo = max(float(lo), MIN_SHADING)
    return Lighting(coefficients, lo, max(float(hi), lo), len(luma))


class UVSurface:
    """The UV layout's texel -> (face, barycentrics) map, for maps of the posed surface.

    Args:
        uvs: (Vt, 2); faces_uv: (F, 3), the right hand's (a left hand's mirrored faces
            permute each face's corners alike in both lists, so its corners pair the same
            vertices with the same UVs and this map serves both sides).
        faces: (F, 3) the right hand's vertex ids, corner by corner with `faces_uv`.
        size: texture side T.
    """

    def __init__(self, uvs: np.ndarray, faces_uv: np.ndarray, faces: np.ndarray, size: int):
        face_id, bary = uv_rasterize(uvs, faces_uv, size)
        self.size = size
        self.covered = face_id >= 0  # (T, T)
        self.flat = np.flatnonzero(self.covered)  # (M,) flat ids of the covered texels
        self.corners = np.asarray(faces, np.int64)[face_id[self.covered]]  # (M, 3)
        self.bary = bary[self.covered]  # (M, 3)

    def texel_points(self, vertices: np.ndarray) -> np.ndarray:
        """(M, 3) the point of the mesh `vertices` (V, 3) at each covered texel (`flat`'s
        order): its face's corners blended by the texel's barycentrics."""
        return np.einsum("mk,mkc->mc", self.bary, np.asarray(vertices, np.float64)[self.corners])

    def texel_normals(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """(T, T, 3) unit normals of the mesh `vertices` (V, 3) with winding `faces` (the
        side's own, for outward normals) at every covered texel; NaN elsewhere."""
        n = vertex_normals(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
        m = np.einsum("mk,mkc->mc", self.bary, n[self.corners])
        m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)
        out = np.full((self.size * self.size, 3), np.nan)
        out[self.flat] = m
        return out.reshape(self.size, self.size, 3)


def sample_normals(normals_map: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(L, 3) normals of samples uv (L, 2): their texels' (`UVSurface.texel_normals`), NaN
    off the layout."""
    return normals_map.reshape(-1, 3)[uv_to_index(uv, normals_map.shape[0])]


def sample_shading(lighting: Lighting, normals_map: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(L,) shading of samples uv (L, 2) through their texels' normals (`texel_normals`);
    1 where a sample's texel has no normal (off the layout)."""
    n = sample_normals(normals_map, uv)
    out = np.ones(len(n))
    ok = np.isfinite(n).all(1)
    out[ok] = lighting.shading(n[ok])
    return out


def shading_map(lighting: Lighting, normals_map: np.ndarray) -> np.ndarray:
    """(T, T) shading of every texel with a normal; 1 elsewhere."""
    out = np.ones(normals_map.shape[:2])
    ok = np.isfinite(normals_map).all(-1)
    out[ok] = lighting.shading(normals_map[ok])
    return out


def delight(
    normals_map: np.ndarray, uv: np.ndarray, rgb: np.ndarray, fit: np.ndarray | None = None
) -> tuple[Lighting, np.ndarray]:
    """Fit the lighting of samples uv (L, 2), rgb (L, 3) in [0, 1] on the texel normals
    (`UVSurface.texel_normals`) and take it out: (lighting, (L, 3) albedo in [0, 1], each
    colour over its texel's shading). fit: indices of the samples fitted to (default all)."""
    chosen = slice(None) if fit is None else fit
    lighting = fit_lighting(sample_normals(normals_map, uv[chosen]), rgb[chosen])
    albedo = np.clip(rgb / sample_shading(lighting, normals_map, uv)[:, None], 0.0, 1.0)
    return lighting, albedo
