"""Procedural, seedable hand skin textures on an asset's UV layout (the open warm-up prior).

`SkinTextureModel(asset).sample(rng)` draws a (224, 224, 3) float32 sRGB texture in
[0, 1] with the asset's UV-validity mask (texels outside it are 0). It stands in for
the HTML PCA model the paper samples during the texture completer's warm-up: skin
tones from very light to very dark, low-frequency colour variation, a lighter and
less saturated palm, nails, knuckle darkening and creases, redder fingertips, and the
paper's corner cases (gloves, tattoos, rings, paint) drawn with small probabilities.

Conventions:
- Texel layout is `handtex.uv`'s (row 0 at v near 1); geometry comes from
  `training.synth.texture_maps` (hand frame: wrist origin, +x fingers, +z thumb side,
  palm +y; metres), so every pattern is a function of the 3D rest surface and stays
  continuous across UV seams.
- Skin colour is built in CIELAB (D65) and converted to sRGB once per sample: tone
  moves L* (lightness) and b* (yellowness), redness is +a*, darkening is -L*.
- Tone is a continuous Monk-scale-like value in [1, 10] (1 very light .. 10 very dark),
  drawn uniformly by default, interpolating `TONE_LAB`.
- Determinism: a sample is a pure function of the generator's state and the overrides.
  Each component draws from its own child generator (seeded from `rng` in a fixed
  order), so enabling a corner case through an override changes only that component.
- Speed: noise is a sum of random 3D Fourier features whose per-texel bases are
  precomputed per asset; a sample is a few small matrix products (~5-10 ms on a laptop
  core).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from handtex.assets import HandAsset
from training.synth.texture_maps import JOINT_FINGER_ID, JOINT_ID, TextureMaps, texture_maps

__all__ = [
    "CORNER_CASE_RATES",
    "TONE_LAB",
    "SkinTexture",
    "SkinTextureModel",
    "lab_to_srgb",
    "randomize_colors",
    "relative_luminance",
    "srgb_to_lab",
    "tone_lab",
]

log = logging.getLogger(__name__)

# Dorsal hand skin in CIELAB (D65) for tones 1..10 (very light .. very dark).
# An approximation, not measured data: L* and b* follow the ranges reported by skin
# colorimetry (Chardon et al. 1991, "Skin colour typology and suntanning pathways",
# and Del Bino & Bernerd 2013, ITA classes from "very light" > 55 deg to "dark" < -30 deg),
# stretched slightly at both ends to cover photographed hands; a* stays in the measured
# 7-14 band. The ITA (atan((L* - 50) / b*)) of the rows runs from +68 deg to -64 deg, so the
# scale spans all six ITA classes the way the 10 Monk Skin Tone swatches span light to dark.
TONE_LAB = np.array(
    [
        [80.0, 7.0, 12.0],   # 1  very light (ITA +68)
        [75.0, 8.0, 14.0],   # 2  very light (+61)
        [70.0, 9.5, 16.0],   # 3  light (+51)
        [65.0, 11.0, 18.0],  # 4  intermediate (+40)
        [59.0, 12.0, 20.0],  # 5  tan (+24)
        [53.0, 13.0, 21.0],  # 6  brown (+8)
        [46.0, 13.0, 20.0],  # 7  brown (-11)
        [39.0, 12.0, 17.0],  # 8  dark (-33)
        [32.0, 10.0, 13.0],  # 9  dark (-54)
        [25.0, 8.0, 9.0],    # 10 dark (-70)
    ],
    dtype=np.float32,
)  # fmt: skip
TONE_RANGE = (1.0, 10.0)

# Probability of each corner case per sample (the paper names gloves, tattoos, rings, paint).
CORNER_CASE_RATES: dict[str, float] = {
    "glove": 0.04,
    "tattoo": 0.06,
    "ring": 0.08,
    "paint": 0.04,
    "nail_polish": 0.05,
}

# Glove fabrics (sRGB): black, white, grey, navy, latex blue, nitrile purple, red, yellow,
# orange, green, beige.
GLOVE_COLORS = np.array(
    [[0.06, 0.06, 0.07], [0.88, 0.88, 0.86], [0.45, 0.46, 0.48], [0.10, 0.14, 0.30],
     [0.35, 0.55, 0.85], [0.45, 0.35, 0.75], [0.70, 0.10, 0.10], [0.85, 0.70, 0.15],
     [0.90, 0.45, 0.10], [0.20, 0.45, 0.20], [0.75, 0.65, 0.50]], dtype=np.float32,
)  # fmt: skip
GLOVE_STYLES = ("uniform", "stripes", "knit", "two_tone", "latex")
# Ring metals (sRGB): gold, silver, rose gold, dark steel.
RING_METALS = {
    "gold": (0.83, 0.66, 0.25), "silver": (0.78, 0.78, 0.80),
    "rose_gold": (0.76, 0.50, 0.42), "dark": (0.22, 0.22, 0.24),
}  # fmt: skip
# Which finger wears a ring (FINGERTIP_ORDER: thumb, index, middle, ring, pinky).
RING_FINGER_PROBS = np.array([0.05, 0.2, 0.15, 0.45, 0.15])
TATTOO_STYLES = ("circle", "star", "strokes", "tribal", "knuckles")
NAIL_POLISH_COLORS = np.array(
    [[0.70, 0.05, 0.10], [0.90, 0.45, 0.60], [0.08, 0.07, 0.08], [0.40, 0.10, 0.45],
     [0.85, 0.70, 0.62], [0.15, 0.35, 0.75]], dtype=np.float32,
)  # fmt: skip

# Base joint of each finger's proximal phalanx (rings, fingerless gloves): the thumb's MCP.
FINGER_BASE_JOINT = np.array(
    [JOINT_ID[n] for n in ("thumb2", "index1", "middle1", "ring1", "pinky1")], dtype=np.int64
)
# Dorsal knuckles (MCP, PIP, DIP; thumb MCP, IP) with the axial width of their darkening (m).
KNUCKLES = [
    (f"{f}{k}", w)
    for f in ("index", "middle", "ring", "pinky")
    for k, w in (("1", 0.0075), ("2", 0.0055), ("3", 0.0045))
]
KNUCKLES += [("thumb2", 0.0065), ("thumb3", 0.005)]
# Palm-side flexion creases: (joint, offset along its bone as a fraction of the bone length).
# The proximal digital crease sits ~40 % down the proximal phalanx (the MCP joint itself lies
# under the distal palmar crease); PIP creases are doubled, DIP and thumb creases sit on the joint.
FINGER_CREASES = [(f"{f}1", 0.40) for f in ("index", "middle", "ring", "pinky")]
FINGER_CREASES += [
    (f"{f}{k}", o)
    for f in ("index", "middle", "ring", "pinky")
    for k, o in (("2", -0.03), ("2", 0.05), ("3", -0.02))
]
FINGER_CREASES += [("thumb2", 0.0), ("thumb3", 0.0)]
# Major palmar creases as polylines in the palm plane, (x, z) / hand length (wrist -> middle
# MCP), right hand, thumb at +z: distal transverse ("heart"), proximal transverse ("head")
# and thenar ("life") creases, placed from anatomy drawings relative to the MCP joints.
PALM_CREASES = [
    [(0.66, -0.56), (0.72, -0.36), (0.79, -0.16), (0.86, 0.02), (0.92, 0.13)],
    [(0.80, 0.31), (0.71, 0.17), (0.63, 0.00), (0.56, -0.18), (0.51, -0.33)],
    [(0.80, 0.31), (0.68, 0.21), (0.53, 0.12), (0.37, 0.09), (0.20, 0.11), (0.08, 0.15)],
]  # fmt: skip


@dataclass
class SkinTexture:
    """One sampled texture.

    Attributes:
        texture: (S, S, 3) float32 sRGB in [0, 1], 0 outside `mask`.
        mask: (S, S) bool valid texels.
        params: what was drawn (tone, corner cases and their settings), JSON-able.
    """

    texture: np.ndarray
    mask: np.ndarray
    params: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------- colour


_XYZ_TO_LINEAR_SRGB = np.array(
    [[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]],
    dtype=np.float32,
)
_D65 = np.array([0.95047, 1.0, 1.08883], dtype=np.float32)


def lab_to_srgb(lab: np.ndarray) -> np.ndarray:
    """CIELAB (D65) (..., 3) -> sRGB (..., 3) in [0, 1] (out-of-gamut values clipped)."""
    lab = np.asarray(lab, dtype=np.float32)
    fy = (lab[..., 0] + 16.0) / 116.0
    f = np.stack([fy + lab[..., 1] / 500.0, fy, fy - lab[..., 2] / 200.0], axis=-1)
    delta = 6.0 / 29.0
    xyz = np.where(f > delta, f**3, 3.0 * delta**2 * (f - 4.0 / 29.0)) * _D65
    linear = np.clip(matmul_rows(xyz.reshape(-1, 3), _XYZ_TO_LINEAR_SRGB.T), 0.0, 1.0)
    linear = linear.reshape(xyz.shape)
    return _encode_srgb(linear)


def srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """sRGB (..., 3) in [0, 1] -> CIELAB (D65) (..., 3)."""
    linear = _decode_srgb(np.asarray(rgb, dtype=np.float64))
    xyz = linear @ np.linalg.inv(_XYZ_TO_LINEAR_SRGB.astype(np.float64)).T / _D65
    delta = 6.0 / 29.0
    f = np.where(xyz > delta**3, np.cbrt(xyz), xyz / (3 * delta**2) + 4.0 / 29.0)
    return np.stack(
        [
            116.0 * f[..., 1] - 16.0,
            500.0 * (f[..., 0] - f[..., 1]),
            200.0 * (f[..., 1] - f[..., 2]),
        ],
        axis=-1,
    )


def relative_luminance(rgb: np.ndarray) -> np.ndarray:
    """sRGB (..., 3) -> relative luminance Y (...,) in [0, 1] (linear light, Rec. 709 weights)."""
    return _decode_srgb(np.asarray(rgb, dtype=np.float64)) @ np.array([0.2126, 0.7152, 0.0722])


def _encode_srgb(linear: np.ndarray) -> np.ndarray:
    return np.where(
        linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1.0 / 2.4) - 0.055
    )


def _decode_srgb(rgb: np.ndarray) -> np.ndarray:
    return np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)


def tone_lab(tone: float) -> np.ndarray:
    """Dorsal skin CIELAB (3,) for a tone in [1, 10], linear between `TONE_LAB` rows."""
    t = float(np.clip(tone, *TONE_RANGE)) - 1.0
    i = min(int(t), len(TONE_LAB) - 2)
    return TONE_LAB[i] + (t - i) * (TONE_LAB[i + 1] - TONE_LAB[i])


def randomize_colors(
    texture: np.ndarray,
    rng: np.random.Generator,
    mask: np.ndarray | None = None,
    *,
    hue_degrees: float = 180.0,
    saturation: tuple[float, float] = (0.5, 1.5),
    brightness: tuple[float, float] = (0.7, 1.3),
    contrast: tuple[float, float] = (0.75, 1.25),
) -> np.ndarray:
    """The paper's colour randomisation: hue/saturation/brightness/contrast jitter.

    The paper randomises "the overall color of the texture" so the completer does not
    collapse onto skin colours and still embeds gloves, tattoos and occluders; hence the
    default hue range is the full circle. All four jitters are one affine colour map
    (a rotation about the grey axis, a blend with luma, a scale, a stretch about the
    masked mean), applied to the valid texels only.

    Args:
        texture: (H, W, 3) float in [0, 1].
        mask: (H, W) bool valid texels; None = every texel. Texels outside stay/become 0.
        hue_degrees: maximum absolute hue rotation.
        saturation, brightness, contrast: ranges of the multiplicative factors.
    Returns:
        (H, W, 3) float32 in [0, 1].
    """
    texture = np.asarray(texture, dtype=np.float32)
    mask = np.ones(texture.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    angle = np.deg2rad(rng.uniform(-hue_degrees, hue_degrees))
    sat = rng.uniform(*saturation)
    gain = rng.uniform(*brightness)
    con = rng.uniform(*contrast)
    # Rodrigues rotation about the grey axis (1, 1, 1) / sqrt(3): a hue rotation.
    k = np.full(3, 1.0 / np.sqrt(3.0))
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    hue = np.cos(angle) * np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * np.outer(k, k)
    luma = np.array([0.299, 0.587, 0.114])
    saturate = sat * np.eye(3) + (1.0 - sat) * np.outer(np.ones(3), luma)
    matrix = gain * saturate @ hue
    pixels = matmul_rows(texture[mask].astype(np.float64), matrix.T)
    mean = pixels.mean(0, keepdims=True) if len(pixels) else 0.0
    pixels = (pixels - mean) * con + mean
    out = np.zeros_like(texture)
    out[mask] = np.clip(pixels, 0.0, 1.0)
    return out


# ----------------------------------------------------------------------------- geometry


class _FourierNoise:
    """Smooth random fields on the surface: sums of random 3D Fourier features.

    The per-texel cos/sin bases (N, 2M) are fixed per asset (seeded), a field is
    `basis @ w` with w ~ N(0, 1/M) drawn per sample: a stationary, approximately
    Gaussian field with unit variance whose wavelengths lie in `wavelengths`.
    """

    def __init__(
        self, position: np.ndarray, wavelengths: tuple[float, float], count: int, seed: int
    ) -> None:
        rng = np.random.default_rng(seed)
        direction = rng.normal(size=(count, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        wavelength = np.exp(rng.uniform(np.log(wavelengths[0]), np.log(wavelengths[1]), count))
        phase = position.astype(np.float64) @ (2 * np.pi / wavelength[:, None] * direction).T
        self.basis = (np.concatenate([np.cos(phase), np.sin(phase)], 1) / np.sqrt(count)).astype(
            np.float32
        )

    def weights(self, rng: np.random.Generator, channels: int) -> np.ndarray:
        """Draw the (2M, channels) weights of `channels` fields (consumes `rng`)."""
        return rng.standard_normal((self.basis.shape[1], channels), dtype=np.float32)

    def fields(self, weights: np.ndarray) -> np.ndarray:
        """(N, channels) float32 unit-variance fields for drawn `weights`."""
        return matmul_rows(self.basis, weights)


def matmul_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`a @ b` for a tall (N, K) `a`, computed in row blocks.

    Blocks stay under OpenBLAS's threading threshold: a threaded GEMM on these small
    products is ~20x slower when the cores are busy (data-loader workers), and single-
    threaded blocks give the same bytes whatever the thread settings.
    """
    out = np.empty((a.shape[0], b.shape[1]), dtype=np.result_type(a, b))
    rows = 1024  # measured: 1-2k rows stay single-threaded and fast, 8k rows do not
    for start in range(0, a.shape[0], rows):
        np.matmul(a[start : start + rows], b, out=out[start : start + rows])
    return out


def _dot3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) . (3,) -> (N,) without a (possibly threaded) BLAS call."""
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _smoothstep(lo: float, hi: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (N,) from 2D points (N, 2) to the union of segments a[k] -> b[k] (K, 2)."""
    ab = b - a
    t = np.clip(
        np.einsum("nkc,kc->nk", points[:, None] - a[None], ab)
        / np.maximum((ab * ab).sum(1), 1e-12),
        0.0,
        1.0,
    )
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - nearest, axis=-1).min(1)


def _line(distance: np.ndarray, width: float) -> np.ndarray:
    """A soft line profile in [0, 1] of the given half-width."""
    return np.exp(-((distance / width) ** 2))


class SkinTextureModel:
    """Procedural hand textures for one asset; per-asset maps and noise bases precomputed.

    Args:
        asset: the hand asset whose UV layout the textures use.
        corner_case_rates: probabilities overriding `CORNER_CASE_RATES` entries.
        seed: seed of the fixed per-asset noise bases (not of the samples).
    """

    def __init__(
        self, asset: HandAsset, corner_case_rates: dict[str, float] | None = None, seed: int = 0
    ) -> None:
        self.maps: TextureMaps = texture_maps(asset)
        rates = dict(CORNER_CASE_RATES)
        unknown = set(corner_case_rates or {}) - set(rates)
        if unknown:
            raise ValueError(f"unknown corner cases {sorted(unknown)}; known: {sorted(rates)}")
        rates.update(corner_case_rates or {})
        self.corner_case_rates = rates
        m = self.maps
        pos = m.position
        self._coarse = _FourierNoise(pos, (0.05, 0.14), 24, seed)
        self._medium = _FourierNoise(pos, (0.012, 0.04), 32, seed + 1)
        self._fine = _FourierNoise(pos, (0.004, 0.010), 32, seed + 2)
        # Line widths cannot go below about half a texel without vanishing between centres.
        self._line_width = max(0.0009, 0.55 * m.texel_size)
        self._precompute_anatomy()
        log.debug("SkinTextureModel: %d texels, texel %.2f mm", m.num_texels, 1e3 * m.texel_size)

    # ------------------------------------------------------------------ per-asset layout

    def _precompute_anatomy(self) -> None:
        m = self.maps
        n = m.num_texels
        dorsal = 1.0 - m.palm_weight
        palm = m.palm_weight
        # Proximal-phalanx coordinate: axial distance from the finger's base joint / bone length.
        base = np.where(m.finger_id >= 0, FINGER_BASE_JOINT[np.maximum(m.finger_id, 0)], 0)
        axial = m.joint_axial[np.arange(n), base]
        self._finger_t = np.where(m.finger_id >= 0, axial / m.bone_length[base], -np.inf).astype(
            np.float32
        )
        self._finger_axial = np.where(m.finger_id >= 0, axial, np.nan).astype(np.float32)

        # Knuckle darkening is a blob around the knuckle's apex (the dorsal texel nearest the
        # joint), not a band around the bone: MCP knuckles are separate bumps.
        knuckle = np.zeros(n, np.float32)
        wrinkle = np.zeros(n, np.float32)
        period = max(0.0032, 2.2 * m.texel_size)
        for name, width in KNUCKLES:
            j = JOINT_ID[name]
            own = (m.finger_id == JOINT_FINGER_ID[j]) | name.endswith("1")
            candidates = np.where(own & (m.palm_weight < 0.15), m.joint_distance[:, j], np.inf)
            apex = m.position[int(np.argmin(candidates))]
            rel = m.position - apex
            along = _dot3(rel, m.bone_direction[j])
            across = np.linalg.norm(rel - along[:, None] * m.bone_direction[j], axis=1)
            # Wider across the finger than along it, like the darker, folded patch over a joint.
            w = np.exp(-((along / width) ** 2) - (across / (1.6 * width)) ** 2)
            knuckle = np.maximum(knuckle, w)
            if not name.endswith("1"):  # skin folds over PIP/DIP (and the thumb IP)
                fold = 0.5 + 0.5 * np.cos(2 * np.pi * m.joint_axial[:, j] / period)
                wrinkle = np.maximum(wrinkle, w * fold * (m.finger_id == JOINT_FINGER_ID[j]))
        self._knuckle = knuckle * dorsal**2
        self._wrinkle = wrinkle * dorsal**2

        crease = np.zeros(n, np.float32)
        for name, offset in FINGER_CREASES:
            j = JOINT_ID[name]
            d = np.abs(m.joint_axial[:, j] - offset * m.bone_length[j])
            own = m.finger_id == JOINT_FINGER_ID[j]
            crease = np.maximum(crease, _line(d, self._line_width) * own)
        palm_xz = m.position[:, [0, 2]] / m.hand_length
        for poly in PALM_CREASES:
            poly = np.asarray(poly, np.float32)
            d = _segment_distance(palm_xz, poly[:-1], poly[1:]) * m.hand_length
            crease = np.maximum(
                crease, 1.2 * _line(d, 1.3 * self._line_width) * (m.finger_id == -1)
            )
        self._crease = np.clip(crease, 0.0, 1.0) * _smoothstep(0.45, 0.9, palm)

        self._fingertip = np.exp(-((m.tip_distance.min(1) / 0.014) ** 2)).astype(np.float32)
        # Back of the hand away from the knuckles and the wrist: veins, freckles, tattoos.
        x = m.position[:, 0] / m.hand_length
        self._back_of_hand = (
            (m.finger_id == -1)
            * _smoothstep(0.05, 0.25, x)
            * _smoothstep(0.95, 0.75, x)
            * dorsal**2
        ).astype(np.float32)

        # Nails: free edge (distal sixth), lunula (proximal sixth), cuticle ring around them.
        nail = m.nail
        self._nail = nail
        free_edge = np.zeros(n, bool)
        lunula = np.zeros(n, bool)
        for f in range(5):
            sel = nail & (m.finger_id == f) if (nail & (m.finger_id == f)).any() else None
            if sel is None:
                continue
            d = m.tip_distance[sel, f]
            free_edge[np.flatnonzero(sel)[d <= np.quantile(d, 0.15)]] = True
            lunula[np.flatnonzero(sel)[d >= np.quantile(d, 0.85)]] = True
        self._nail_free_edge = np.flatnonzero(free_edge)
        self._nail_lunula = np.flatnonzero(lunula)
        nail_img = m.to_image(nail)
        ring = ndimage.binary_dilation(nail_img, iterations=1) & ~nail_img & m.mask
        self._cuticle = np.flatnonzero(ring[m.rows, m.cols])
        self._nail_ids = np.flatnonzero(nail)

        # One dorsal texel per finger at mid proximal phalanx (knuckle tattoos).
        self._finger_dorsal_centre = np.array(
            [
                int(
                    np.argmin(
                        np.where(
                            (m.finger_id == f) & (m.palm_weight < 0.1),
                            np.abs(self._finger_t - 0.5) + 10 * (self._finger_t == -np.inf),
                            np.inf,
                        )
                    )
                )
                for f in range(5)
            ]
        )

    # ------------------------------------------------------------------ sampling

    def sample(self, rng: np.random.Generator, **overrides: Any) -> SkinTexture:
        """Draw one texture.

        Args:
            rng: the only source of randomness (same state + same overrides = same bytes).
            **overrides: fix any entry of `params` instead of drawing it, e.g. `tone=9.5`,
                `glove=True`, `glove_style="knit"`, `fingerless=True`, `tattoo=True`,
                `tattoo_style="strokes"`, `ring=True`, `ring_finger=3`, `paint=False`,
                `nail_polish=True`. Unknown names raise ValueError.
        Returns:
            SkinTexture with texture (S, S, 3) float32, mask (S, S) bool, params.
        """
        # Fixed order of child streams: adding an override never shifts another component.
        streams = [np.random.default_rng(s) for s in rng.integers(0, 2**63, size=8)]
        params: dict[str, Any] = {}
        used: set[str] = set()

        def draw(name: str, fn: Callable[[], Any]) -> Any:
            value = fn()  # always consume the stream, so overrides keep other draws fixed
            if name in overrides:
                used.add(name)
                value = overrides[name]
            params[name] = _jsonable(value)
            return value

        rgb = self._skin(streams[0], streams[1], draw)
        rgb = self._ring(rgb, streams[2], draw)
        rgb = self._tattoo(rgb, streams[3], draw)
        rgb = self._paint(rgb, streams[4], draw)
        rgb = self._nail_polish(rgb, streams[5], draw)
        rgb = self._glove(rgb, streams[6], draw)
        unknown = set(overrides) - used
        if unknown:
            raise ValueError(
                f"unknown texture parameters {sorted(unknown)}; known: {sorted(params)}"
            )
        texture = self.maps.to_image(np.clip(rgb, 0.0, 1.0).astype(np.float32))
        return SkinTexture(texture=texture, mask=self.maps.mask.copy(), params=params)

    def _flag(self, name: str, rng: np.random.Generator, draw: Callable) -> bool:
        return bool(draw(name, lambda: bool(rng.random() < self.corner_case_rates[name])))

    def _skin(
        self, rng: np.random.Generator, noise_rng: np.random.Generator, draw: Callable
    ) -> np.ndarray:
        """Bare skin (N, 3) sRGB: tone, palm, variation, knuckles, creases, tips, nails."""
        m = self.maps
        tone = float(draw("tone", lambda: rng.uniform(*TONE_RANGE)))
        dark = (np.clip(tone, *TONE_RANGE) - 1.0) / 9.0  # 0 very light .. 1 very dark
        under_a = draw("undertone_a", lambda: rng.normal(0.0, 1.0))
        under_b = draw("undertone_b", lambda: rng.normal(0.0, 2.0))
        dorsum = tone_lab(tone) + np.array([0.0, under_a, under_b], np.float32)
        # Palms carry far less melanin: the darker the dorsum, the bigger the lift (about
        # +4 L* for very light skin, +25 for very dark); light palms are pinker and less yellow,
        # dark palms keep a warm tan (their chroma rises with the lightness).
        lift = draw("palm_lift", lambda: (4.0 + 21.0 * dark) * rng.uniform(0.8, 1.2))
        palm_lab = dorsum + np.array([lift, 0.5 + 1.5 * dark, 5.0 * dark - 3.0], np.float32)
        variation = draw("variation", lambda: rng.uniform(0.5, 1.5))
        knuckle_amt = draw("knuckle", lambda: (1.5 + 6.0 * dark) * rng.uniform(0.5, 1.3))
        crease_amt = draw("crease", lambda: (7.0 + 8.0 * dark) * rng.uniform(0.6, 1.3))
        redness = draw("redness", lambda: (5.0 - 2.5 * dark) * rng.uniform(0.5, 1.5))
        veins = bool(draw("veins", lambda: bool(rng.random() < 0.7 * (1.0 - dark))))
        freckles = bool(draw("freckles", lambda: bool(rng.random() < 0.25 * (1.0 - dark) ** 2)))

        coarse = self._coarse.fields(self._coarse.weights(noise_rng, 4))
        medium = self._medium.fields(self._medium.weights(noise_rng, 4))
        fine = self._fine.fields(self._fine.weights(noise_rng, 1))[:, 0]
        pores = noise_rng.standard_normal(m.num_texels, dtype=np.float32)

        # Palm/dorsum border: sharper on dark skin, wavy rather than a clean normal threshold.
        sharp = 0.45 - 0.3 * dark
        palm = _smoothstep(0.5 - sharp, 0.5 + sharp, m.palm_weight + 0.12 * medium[:, 0])
        lab = dorsum[None] + palm[:, None] * (palm_lab - dorsum)[None]
        lab[:, 0] += variation * (2.0 * coarse[:, 0] + 0.8 * medium[:, 1] + 0.5 * pores)
        lab[:, 1] += variation * (1.2 * coarse[:, 1] + 0.8 * np.maximum(medium[:, 2], 0.0))
        lab[:, 2] += variation * 1.2 * coarse[:, 2]
        # Palm eminences and fingertips are redder (capillaries show through thinner melanin).
        lab[:, 1] += palm * 1.0 * (1.0 + coarse[:, 3]) * (1.0 - 0.5 * dark)
        lab[:, 1] += redness * self._fingertip
        lab[:, 0] -= 0.4 * redness * self._fingertip
        # Knuckles darker (hyperpigmented on dark skin, reddish on light skin) and folded.
        lab[:, 0] -= knuckle_amt * (self._knuckle + 0.5 * self._wrinkle)
        lab[:, 1] += (1.5 - dark) * self._knuckle
        line_noise = 0.65 + 0.35 * np.tanh(medium[:, 3])  # creases fade in and out
        lab[:, 0] -= crease_amt * self._crease * line_noise
        lab[:, 1] += 1.0 * self._crease
        if veins:  # bluish, faint, only visible through light skin on the back of the hand
            vein = _line(medium[:, 3], 0.12) * self._back_of_hand * (1.0 - dark)
            lab += vein[:, None] * np.array([-2.5, -1.5, -5.0], np.float32)
        if freckles:
            spot = _smoothstep(1.3, 1.9, fine) * (1.0 - palm) * (0.5 + 0.5 * self._back_of_hand)
            lab += spot[:, None] * np.array([-7.0, 2.0, 5.0], np.float32)
        self._nails_lab(lab, dark)
        return lab_to_srgb(lab)

    def _nails_lab(self, lab: np.ndarray, dark: float) -> None:
        """Nail plates in place: translucent pink over the skin, whitish free edge, cuticle."""
        nail = self._nail_ids
        if not nail.size:
            return
        bed = np.array([82.0 - 12.0 * dark, 13.0, 8.0 + 4.0 * dark], np.float32)
        lab[nail] = 0.4 * lab[nail] + 0.6 * bed
        lab[self._nail_lunula] += np.array([4.0, -3.0, -1.0], np.float32)
        lab[self._nail_free_edge] = 0.5 * lab[self._nail_free_edge] + 0.5 * np.array(
            [84.0 - 6.0 * dark, 3.0, 10.0], np.float32
        )
        lab[self._cuticle] += np.array([-4.0, 3.0, 1.0], np.float32)

    def _ring(self, rgb: np.ndarray, rng: np.random.Generator, draw: Callable) -> np.ndarray:
        """A metal band around one finger's proximal phalanx (texels by 3D position)."""
        m = self.maps
        on = self._flag("ring", rng, draw)
        finger = int(draw("ring_finger", lambda: int(rng.choice(5, p=RING_FINGER_PROBS))))
        metal = draw("ring_metal", lambda: str(rng.choice(list(RING_METALS))))
        centre = draw("ring_position", lambda: rng.uniform(0.3, 0.55))
        width = draw("ring_width", lambda: rng.uniform(0.0025, 0.007))
        light = rng.normal(size=3)
        if not on:
            return rgb
        length = m.bone_length[FINGER_BASE_JOINT[finger]]
        band = (m.finger_id == finger) & (
            np.abs(self._finger_t - centre) * length <= 0.5 * max(width, m.texel_size)
        )
        # Fake reflections: metal brightness follows the normal against a random direction.
        shade = 0.75 + 0.45 * np.tanh(2.0 * _dot3(m.normal[band], light / np.linalg.norm(light)))
        out = rgb.copy()
        out[band] = np.clip(np.asarray(RING_METALS[metal], np.float32) * shade[:, None], 0, 1)
        return out

    def _tattoo(self, rgb: np.ndarray, rng: np.random.Generator, draw: Callable) -> np.ndarray:
        """Ink shapes on the dorsum, drawn in the tangent plane at a random dorsal point."""
        m = self.maps
        on = self._flag("tattoo", rng, draw)
        style = str(draw("tattoo_style", lambda: str(rng.choice(TATTOO_STYLES))))
        coloured = bool(draw("tattoo_coloured", lambda: bool(rng.random() < 0.25)))
        ink = (
            rng.uniform(0.15, 0.8, 3).astype(np.float32)
            if coloured
            else np.array([0.10, 0.12, 0.18], np.float32) * rng.uniform(0.8, 1.4)
        )
        opacity = rng.uniform(0.6, 0.95)
        centre_weights = self._back_of_hand / self._back_of_hand.sum()
        centre = int(rng.choice(m.num_texels, p=centre_weights))
        radius = rng.uniform(0.008, 0.022)
        stroke_count = int(rng.integers(2, 6))
        strokes = rng.uniform(-1.0, 1.0, (stroke_count, 2, 2))
        stroke_width = rng.uniform(0.0008, 0.002)
        points = int(rng.integers(5, 8))
        tribal_weights = self._medium.weights(rng, 1)
        if not on:
            return rgb
        alpha = np.zeros(m.num_texels, np.float32)
        soft = 0.5 * m.texel_size
        if style == "knuckles":  # small glyphs on the four fingers' proximal dorsal segments
            for f in range(1, 5):
                st, depth = self._tangent_coords(self._finger_dorsal_centre[f])
                glyph = strokes * 0.005
                d = _segment_distance(st, glyph[:, 0], glyph[:, 1])
                alpha = np.maximum(
                    alpha,
                    _smoothstep(stroke_width + soft, stroke_width - soft, d)
                    * (depth < 0.006)
                    * (m.finger_id == f),
                )
        else:
            st, depth = self._tangent_coords(centre)
            r = np.linalg.norm(st, axis=1)
            if style == "circle":
                d = np.abs(r - radius)
                w = 2 * stroke_width
                alpha = _smoothstep(w + soft, w - soft, d)
            elif style == "star":
                theta = np.arctan2(st[:, 1], st[:, 0])
                edge = radius * (0.6 + 0.4 * np.cos(points * theta))
                alpha = _smoothstep(edge + soft, edge - soft, r)
            elif style == "strokes":
                d = _segment_distance(st, strokes[:, 0] * radius, strokes[:, 1] * radius)
                alpha = _smoothstep(stroke_width + soft, stroke_width - soft, d)
            else:  # tribal: ridges of a smooth field inside a disk, continuous over seams
                tribal = self._medium.fields(tribal_weights)[:, 0]
                alpha = _line(tribal, 0.45) * _smoothstep(radius, 0.8 * radius, r)
            alpha = alpha * (depth < 0.01)
        # Dorsum only: the tangent-plane shapes must not bleed through to the palm side.
        alpha = (alpha * _smoothstep(0.5, 0.2, m.palm_weight) * opacity)[:, None]
        return rgb * (1.0 - alpha + alpha * ink)  # ink absorbs: multiply, subtle on dark skin

    def _tangent_coords(self, centre: int) -> tuple[np.ndarray, np.ndarray]:
        """Texel positions in the tangent plane at texel `centre`: (N, 2) coords, (N,) depth."""
        m = self.maps
        n = m.normal[centre]
        e1 = np.array([1.0, 0.0, 0.0], np.float32) - n[0] * n
        e1 /= max(np.linalg.norm(e1), 1e-6)
        e2 = np.cross(n, e1)
        rel = m.position - m.position[centre]
        return np.stack([_dot3(rel, e1), _dot3(rel, e2)], 1), np.abs(_dot3(rel, n))

    def _paint(self, rgb: np.ndarray, rng: np.random.Generator, draw: Callable) -> np.ndarray:
        """Saturated paint blobs: thresholded smooth fields, a few colours."""
        on = self._flag("paint", rng, draw)
        count = int(draw("paint_colors", lambda: int(rng.integers(1, 4))))
        threshold = rng.uniform(1.0, 1.8, 3)
        hue = rng.uniform(0.0, 1.0, 3)
        sat = rng.uniform(0.7, 1.0, 3)
        val = rng.uniform(0.5, 1.0, 3)
        coarse_weights = self._coarse.weights(rng, 3)
        medium_weights = self._medium.weights(rng, 3)
        if not on:
            return rgb
        field_ = 0.6 * self._coarse.fields(coarse_weights) + 0.8 * self._medium.fields(
            medium_weights
        )
        out = rgb.copy()
        for k in range(count):
            alpha = _smoothstep(threshold[k], threshold[k] + 0.12, field_[:, k])[:, None]
            colour = _hsv_to_rgb(hue[k], sat[k], val[k])
            out = out * (1.0 - alpha) + alpha * colour
        return out

    def _nail_polish(self, rgb: np.ndarray, rng: np.random.Generator, draw: Callable) -> np.ndarray:
        on = self._flag("nail_polish", rng, draw)
        colour = NAIL_POLISH_COLORS[int(rng.integers(len(NAIL_POLISH_COLORS)))]
        if not on or not self._nail_ids.size:
            return rgb
        out = rgb.copy()
        out[self._nail_ids] = colour
        return out

    def _glove(self, rgb: np.ndarray, rng: np.random.Generator, draw: Callable) -> np.ndarray:
        """Fabric over the whole hand (optionally fingerless): uniform or patterned."""
        m = self.maps
        on = self._flag("glove", rng, draw)
        style = str(draw("glove_style", lambda: str(rng.choice(GLOVE_STYLES))))
        fingerless = bool(draw("fingerless", lambda: bool(rng.random() < 0.25)))

        def fabric() -> np.ndarray:
            if rng.random() < 0.7:
                return GLOVE_COLORS[int(rng.integers(len(GLOVE_COLORS)))]
            return _hsv_to_rgb(rng.uniform(), rng.uniform(0.2, 0.9), rng.uniform(0.15, 0.95))

        colour_a, colour_b = fabric(), fabric()
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        period = rng.uniform(0.008, 0.025)
        cut = rng.uniform(0.3, 0.6)
        fine_weights = self._fine.weights(rng, 1)
        if not on:
            return rgb
        fine = self._fine.fields(fine_weights)[:, 0]
        base = np.repeat(colour_a[None], m.num_texels, 0).astype(np.float32)
        if style == "stripes":
            stripe = _smoothstep(
                -0.2, 0.2, np.sin(2 * np.pi * _dot3(m.position, direction) / period)
            )
            base = base + stripe[:, None] * (colour_b - colour_a)
        elif style == "two_tone":  # e.g. work gloves with a coated palm
            base = base + _smoothstep(0.4, 0.6, m.palm_weight)[:, None] * (colour_b - colour_a)
        shade = 1.0 + (0.08 if style == "knit" else 0.03) * fine
        cloth = np.clip(base * shade[:, None], 0.0, 1.0)
        cover = np.ones(m.num_texels, np.float32)
        if fingerless:
            cover = np.where(self._finger_t > cut, 0.0, 1.0).astype(np.float32)
        alpha = (cover * (0.75 if style == "latex" else 1.0))[:, None]  # latex is translucent
        return rgb * (1.0 - alpha) + alpha * cloth


def _hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    """One HSV colour (h in [0, 1)) -> sRGB (3,) float32."""
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    return np.array(
        [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i], dtype=np.float32
    )


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
