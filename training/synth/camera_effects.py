"""What a phone camera does to a picture after the light: defocus, motion blur, exposure and
white balance, sensor noise, resampling and JPEG.

`CameraEffects` holds the ranges; `apply_camera(rng, image, scale, effects)` draws one
camera's settings from `rng` (always the same draws in the same order, so a sample stays a
function of (seed, index)) and returns the uint8 photo. Lengths are in pixels of the full
photo; `scale` (output pixels per full-photo pixel) maps them onto a crop rendered straight
at another resolution, so a crop and the full image of one sample are equally sharp.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import cv2
import numpy as np
from PIL import Image

REFERENCE_HAND_PX = 200.0  # blur lengths are for a hand this long in the photo
HAND_SCALE_RANGE = (0.3, 2.5)


@dataclass(frozen=True)
class CameraEffects:
    """Ranges (low, high), uniform, and the chance of each effect.

    Mild on purpose: at twice these strengths (defocus 0.4-1.8 px for 60%, JPEG 35-95,
    shot noise to 0.04) MediaPipe's PCK@0.10 on 100 renders fell from 0.55 to 0.44, each
    effect a little (defocus -0.04, JPEG + resampling -0.05, noise, tone -0.015); phone
    photos of hands are mostly sharp and well compressed.

    defocus_prob / defocus_sigma: Gaussian blur, sigma in full-photo pixels.
    motion_prob / motion_length: a straight motion streak of that length (pixels), any angle.
    exposure: brightness gain; white_balance: per-channel gain spread (std).
    gamma: tone curve exponent applied after exposure.
    shot_noise / read_noise: sensor noise std at full white (signal-dependent, sqrt) and the
        signal-independent floor, 0-1 units.
    resample_prob / resample_scale: downscaled and scaled back (a resized, re-shared photo).
    jpeg_prob / jpeg_quality: JPEG compression at a quality drawn in that range.
    """

    defocus_prob: float = 0.35
    defocus_sigma: tuple[float, float] = (0.3, 1.2)
    motion_prob: float = 0.15
    motion_length: tuple[float, float] = (1.5, 5.0)
    exposure: tuple[float, float] = (0.9, 1.1)
    white_balance: float = 0.03
    gamma: tuple[float, float] = (0.9, 1.1)
    shot_noise: tuple[float, float] = (0.003, 0.02)
    read_noise: tuple[float, float] = (0.001, 0.006)
    resample_prob: float = 0.2
    resample_scale: tuple[float, float] = (0.6, 0.9)
    jpeg_prob: float = 0.8
    jpeg_quality: tuple[int, int] = (60, 95)


def gaussian_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W, 3) float32 blurred by a Gaussian of `sigma` pixels (no-op below 0.1)."""
    if sigma < 0.1:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)


def motion_blur(image: np.ndarray, length: float, angle: float) -> np.ndarray:
    """(H, W, 3) float32 smeared along a line of `length` pixels at `angle` (radians)."""
    if length < 1.0:
        return image
    size = int(np.ceil(length)) | 1  # odd, so the streak is centred
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    d = np.array([np.cos(angle), np.sin(angle)]) * (length - 1) / 2
    a, b = (tuple(int(v) for v in np.round((c + sign * d) * 16)) for sign in (-1, 1))
    cv2.line(kernel, a, b, 1.0, thickness=1, lineType=cv2.LINE_AA, shift=4)  # 1/16 px ends
    kernel /= max(kernel.sum(), 1e-6)
    return cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT)


def jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """(H, W, 3) uint8 through a JPEG encode/decode at `quality` (4:2:0 chroma, as phones)."""
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=int(quality), subsampling=2)
    with Image.open(io.BytesIO(buf.getvalue())) as im:
        return np.asarray(im.convert("RGB"))


def resample(image: np.ndarray, factor: float) -> np.ndarray:
    """(H, W, 3) float32 shrunk by `factor` (area) and enlarged back (bilinear)."""
    h, w = image.shape[:2]
    small = cv2.resize(
        image, (max(1, round(w * factor)), max(1, round(h * factor))), interpolation=cv2.INTER_AREA
    )
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def apply_camera(
    rng: np.random.Generator,
    image: np.ndarray,
    scale: float,
    fx: CameraEffects,
    hand_px: float = REFERENCE_HAND_PX,
) -> np.ndarray:
    """One camera's effects on a rendered image.

    Args:
        image: (H, W, 3) float RGB in [0, 1] (values above 1 clip like a sensor).
        scale: output pixels per full-photo pixel (1 for the full photo, 256 / box side for
            a crop rendered at 256 px).
        hand_px: the hand's keypoint box side in full-photo pixels: blur lengths are for a
            hand of `REFERENCE_HAND_PX` and scale with it (a photo where a hand is small was
            mostly shrunk from a larger sensor image, its blur with it).
    Returns:
        (H, W, 3) uint8.
    """
    # Every draw happens whatever is applied, so the stream has one fixed length.
    u = rng.random(4)
    sigma = rng.uniform(*fx.defocus_sigma)
    length, angle = rng.uniform(*fx.motion_length), rng.uniform(0.0, np.pi)
    gain = rng.uniform(*fx.exposure) * (1.0 + rng.normal(0.0, fx.white_balance, 3))
    gamma = rng.uniform(*fx.gamma)
    shot, read = rng.uniform(*fx.shot_noise), rng.uniform(*fx.read_noise)
    factor = rng.uniform(*fx.resample_scale)
    quality = int(rng.integers(fx.jpeg_quality[0], fx.jpeg_quality[1] + 1))
    img = np.ascontiguousarray(image, np.float32)
    size = float(np.clip(hand_px / REFERENCE_HAND_PX, *HAND_SCALE_RANGE))
    if u[0] < fx.defocus_prob:
        img = gaussian_blur(img, sigma * scale * size)
    if u[1] < fx.motion_prob:
        img = motion_blur(img, length * scale * size, angle)
    img = np.clip(img * gain.astype(np.float32), 0.0, 1.0) ** np.float32(gamma)
    # Noise is per sensor pixel: at the output's resolution, whatever `scale` is.
    std = np.sqrt(shot**2 * img + read**2).astype(np.float32)
    img = img + std * rng.standard_normal(img.shape, dtype=np.float32)
    # A crop rendered finer than the photo it stands for holds detail no photo has: take it
    # down to the photo's resolution (times a re-share's downscale when drawn).
    shrink = (factor if u[2] < fx.resample_prob else 1.0) / max(scale, 1.0)
    if shrink < 0.98:
        img = resample(img, shrink)
    out = (np.clip(img, 0.0, 1.0) * 255.0).round().astype(np.uint8)
    if u[3] < fx.jpeg_prob:
        out = jpeg(out, quality)
    return out
