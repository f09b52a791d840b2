"""Backgrounds for synthetic crops: procedural (gradients, noise, clutter) or user photos.

All generators are numpy, deterministic in the `rng` they are given, and return
(S, S, 3) float32 RGB in [0, 1].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFilter

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".webp", ".bmp"}


def smooth_noise(rng: np.random.Generator, size: int, cells: int, channels: int = 3) -> np.ndarray:
    """Value noise: a random (cells x cells) grid upsampled bicubically to (size, size, C)."""
    grid = rng.random((cells, cells, channels)).astype(np.float32)
    out = [
        np.asarray(Image.fromarray(grid[..., c]).resize((size, size), Image.Resampling.BICUBIC))
        for c in range(channels)
    ]
    return np.clip(np.stack(out, -1), 0.0, 1.0)


def gradient(rng: np.random.Generator, size: int) -> np.ndarray:
    """A linear gradient between two random colours in a random direction."""
    a, b = rng.random(3), rng.random(3)
    theta = rng.uniform(0, 2 * np.pi)
    y, x = np.mgrid[0:size, 0:size] / size - 0.5
    t = np.clip(0.5 + x * np.cos(theta) + y * np.sin(theta), 0, 1)[..., None]
    return (a * (1 - t) + b * t).astype(np.float32)


def clutter(rng: np.random.Generator, size: int, count: int | None = None) -> np.ndarray:
    """Random rectangles, ellipses and polygons over a noisy base: an indoor-ish mess."""
    base = 0.5 * gradient(rng, size) + 0.5 * smooth_noise(rng, size, int(rng.integers(2, 8)))
    img = Image.fromarray((base * 255).astype(np.uint8))
    draw = ImageDraw.Draw(img)
    for _ in range(count if count is not None else int(rng.integers(4, 20))):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x0, y0 = rng.uniform(-0.2, 1.0, 2) * size
        w, h = rng.uniform(0.05, 0.6, 2) * size
        kind = rng.integers(3)
        if kind == 0:
            draw.rectangle([x0, y0, x0 + w, y0 + h], fill=colour)
        elif kind == 1:
            draw.ellipse([x0, y0, x0 + w, y0 + h], fill=colour)
        else:
            pts = rng.uniform(-0.1, 1.1, (int(rng.integers(3, 7)), 2)) * size
            draw.polygon([tuple(p) for p in pts], fill=colour)
    return np.asarray(img, dtype=np.float32) / 255.0


class BackgroundSource:
    """Draws backgrounds: procedural kinds, plus photos from `folder` when one is given.

    Args:
        folder: optional directory of images (searched recursively); a random square
            region of a random photo is used with probability `photo_prob`.
        photo_like_prob: chance of a procedural room, desk or outdoor scene (`photo_like`)
            instead of the abstract kinds.
    """

    def __init__(
        self,
        folder: str | Path | None = None,
        photo_prob: float = 0.5,
        photo_like_prob: float = 0.0,
    ):
        self.photos: list[Path] = []
        if folder is not None:
            folder = Path(folder)
            if not folder.is_dir():
                raise FileNotFoundError(f"background folder not found: {folder}")
            self.photos = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self.photos:
                raise FileNotFoundError(f"no images ({sorted(IMAGE_SUFFIXES)}) under {folder}")
        self.photo_prob = photo_prob if self.photos else 0.0
        self.photo_like_prob = photo_like_prob

    def sample(self, rng: np.random.Generator, size: int) -> tuple[np.ndarray, str]:
        """(size, size, 3) float32 background and the kind drawn."""
        if rng.random() < self.photo_prob:
            return self._photo(rng, size), "photo"
        # Drawn only when enabled, so the procedural kinds' stream is unchanged without it.
        if self.photo_like_prob > 0 and rng.random() < self.photo_like_prob:
            return photo_like(rng, size), "photo_like"
        kind = ("gradient", "noise", "clutter")[rng.choice(3, p=[0.15, 0.25, 0.6])]
        if kind == "gradient":
            img = gradient(rng, size)
        elif kind == "noise":
            img = smooth_noise(rng, size, int(rng.integers(2, 16)))
        else:
            img = clutter(rng, size)
        # Uniform random colours are far more saturated than rooms are: pull towards grey.
        grey = img.mean(-1, keepdims=True)
        return (grey + (img - grey) * rng.uniform(0.15, 0.8)).astype(np.float32), kind

    def _photo(self, rng: np.random.Generator, size: int) -> np.ndarray:
        path = self.photos[int(rng.integers(len(self.photos)))]
        with Image.open(path) as im:
            im = im.convert("RGB")
            side = int(min(im.size) * rng.uniform(0.3, 1.0))
            x0 = int(rng.integers(0, im.size[0] - side + 1))
            y0 = int(rng.integers(0, im.size[1] - side + 1))
            im = im.crop((x0, y0, x0 + side, y0 + side)).resize((size, size), Image.BILINEAR)
        return np.asarray(im, dtype=np.float32) / 255.0


# -- photo-like scenes ------------------------------------------------------------------------
# Colours of rooms, furniture, skies and plants, as (hue 0-1, saturation, value) ranges: real
# backgrounds are mostly dull, with a few brighter objects.
_MUTED = ((0.0, 1.0), (0.0, 0.3), (0.25, 0.95))
_WOOD = ((0.05, 0.11), (0.35, 0.7), (0.25, 0.75))


def _hsv(rng: np.random.Generator, ranges=_MUTED) -> np.ndarray:
    (h0, h1), (s0, s1), (v0, v1) = ranges
    h, s, v = rng.uniform(h0, h1), rng.uniform(s0, s1), rng.uniform(v0, v1)
    rgb = (
        np.asarray(
            Image.new("HSV", (1, 1), (int(h * 255), int(s * 255), int(v * 255))).convert("RGB"),
            np.float32,
        )[0, 0]
        / 255.0
    )
    return rgb


def _surface(rng: np.random.Generator, size: int, base: np.ndarray) -> np.ndarray:
    """(size, size, 3) a material in colour `base`: plain, wood grain, fabric or tiles."""
    kind = int(rng.integers(4))
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if kind == 1:  # wood: stretched, warped rings
        theta = rng.uniform(0, np.pi)
        u = x * np.cos(theta) + y * np.sin(theta)
        warp = smooth_noise(rng, size, 4, 1)[..., 0]
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (u * rng.uniform(8, 30) + 3 * warp))
        tex = 1.0 + 0.18 * (grain[..., None] - 0.5)
    elif kind == 2:  # fabric: fine noise
        tex = 1.0 + 0.12 * (smooth_noise(rng, size, int(rng.integers(40, 120)), 1) - 0.5)
    elif kind == 3:  # tiles: a grid of grout lines
        n = rng.uniform(3, 12)
        line = (np.minimum((x * n) % 1, (y * n) % 1) < 0.04)[..., None]
        tex = np.where(line, 0.75, 1.0) * (1 + 0.05 * (smooth_noise(rng, size, 8, 1) - 0.5))
    else:
        tex = 1.0 + 0.08 * (smooth_noise(rng, size, int(rng.integers(2, 6)), 1) - 0.5)
    return np.clip(base * tex, 0, 1).astype(np.float32)


def photo_like(rng: np.random.Generator, size: int) -> np.ndarray:
    """A room, a desk or outdoors: large dull surfaces, a few objects with shading, a window
    or the sky, lit unevenly, then defocused (the camera focuses on the hand)."""
    kind = ("room", "desk", "outdoor")[rng.choice(3, p=[0.55, 0.25, 0.2])]
    y = np.mgrid[0:size, 0:size][0].astype(np.float32) / size
    if kind == "outdoor":
        sky = np.stack([_hsv(rng, ((0.5, 0.65), (0.05, 0.5), (0.6, 1.0))), np.ones(3) * 0.95])
        horizon = rng.uniform(0.2, 0.7)
        t = np.clip(y / horizon, 0, 1)[..., None]
        img = sky[0] * (1 - t) + sky[1] * t
        ground = _hsv(rng, ((0.15, 0.4), (0.2, 0.6), (0.15, 0.6)))
        leaves = ground * (0.6 + 0.8 * smooth_noise(rng, size, int(rng.integers(12, 40)), 1))
        edge = horizon + 0.1 * (smooth_noise(rng, size, 6, 1)[..., 0] - 0.5)
        img = np.where((y > edge)[..., None], leaves, img)
    else:
        wall = _surface(rng, size, _hsv(rng))
        lower = _surface(rng, size, _hsv(rng, _WOOD if rng.random() < 0.5 else _MUTED))
        split = rng.uniform(0.3, 0.9) if kind == "room" else rng.uniform(-0.2, 0.3)
        tilt = rng.uniform(-0.15, 0.15)
        x = np.mgrid[0:size, 0:size][1].astype(np.float32) / size
        img = np.where((y > split + tilt * (x - 0.5))[..., None], lower, wall)
    canvas = Image.fromarray((np.clip(img, 0, 1) * 255).astype(np.uint8))
    draw = ImageDraw.Draw(canvas)
    for _ in range(int(rng.integers(1, 7))):  # furniture, frames, doors, a window
        window = rng.random() < 0.15
        colour = np.ones(3) * rng.uniform(0.85, 1.0) if window else _hsv(rng)
        x0, y0 = rng.uniform(-0.2, 0.9, 2) * size
        w, h = rng.uniform(0.1, 0.7, 2) * size
        fill = tuple(int(c * 255) for c in np.clip(colour, 0, 1))
        if rng.random() < 0.7:
            draw.rectangle([x0, y0, x0 + w, y0 + h], fill=fill)
        else:
            draw.ellipse([x0, y0, x0 + w, y0 + h], fill=fill)
    img = np.asarray(canvas, np.float32) / 255.0
    # Uneven light: a broad bright spot and a vignette.
    cy, cx = rng.uniform(0, 1, 2)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    spot = np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / rng.uniform(0.1, 0.6))
    img = img * (rng.uniform(0.55, 0.85) + rng.uniform(0.15, 0.5) * spot[..., None])
    sigma = rng.uniform(0.0, 0.012) * size
    if sigma > 0.3:
        img = (
            np.asarray(
                Image.fromarray((np.clip(img, 0, 1) * 255).astype(np.uint8)).filter(
                    ImageFilter.GaussianBlur(sigma)
                ),
                np.float32,
            )
            / 255.0
        )
    return np.clip(img, 0, 1).astype(np.float32)
