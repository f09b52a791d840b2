"""Backgrounds for synthetic crops: procedural (gradients, noise, clutter) or user photos.

All generators are numpy, deterministic in the `rng` they are given, and return
(S, S, 3) float32 RGB in [0, 1].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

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
    """

    def __init__(self, folder: str | Path | None = None, photo_prob: float = 0.5):
        self.photos: list[Path] = []
        if folder is not None:
            folder = Path(folder)
            if not folder.is_dir():
                raise FileNotFoundError(f"background folder not found: {folder}")
            self.photos = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self.photos:
                raise FileNotFoundError(f"no images ({sorted(IMAGE_SUFFIXES)}) under {folder}")
        self.photo_prob = photo_prob if self.photos else 0.0

    def sample(self, rng: np.random.Generator, size: int) -> tuple[np.ndarray, str]:
        """(size, size, 3) float32 background and the kind drawn."""
        if rng.random() < self.photo_prob:
            return self._photo(rng, size), "photo"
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
