"""Occluders: objects in front of part of the hand, so keypoints get occluded labels.

An occluder is drawn in image space over the crop, always in front of the hand
(it is what a held object, a sleeve or another hand would be). It is returned as
a coverage mask and a colour layer; the engine composites it last and marks
every keypoint under it as occluded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from training.synth.background import smooth_noise


@dataclass
class Occluder:
    """mask (S, S) bool coverage; rgb (S, S, 3) float32 colour where covered; kind."""

    mask: np.ndarray
    rgb: np.ndarray
    kind: str


def sample_occluder(
    rng: np.random.Generator, size: int, hand_box: np.ndarray, max_cover: float = 0.6
) -> Occluder:
    """One random occluder overlapping the hand box.

    Args:
        hand_box: (4,) x1, y1, x2, y2 of the hand in crop pixels.
        max_cover: largest occluder extent as a fraction of the hand box side.
    """
    x1, y1, x2, y2 = hand_box
    side = max(x2 - x1, y2 - y1, 8.0)
    cx, cy = rng.uniform([x1, y1], [x2, y2])
    w, h = rng.uniform(0.15, max_cover, 2) * side
    img = Image.new("L", (size, size), 0)
    draw = ImageDraw.Draw(img)
    kind = ("ellipse", "box", "bar", "polygon")[int(rng.integers(4))]
    if kind == "ellipse":
        draw.ellipse([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], fill=255)
    elif kind == "box":
        draw.rectangle([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], fill=255)
    elif kind == "bar":  # a long thin object (pen, handle) at a random angle
        theta = rng.uniform(0, np.pi)
        d = np.array([np.cos(theta), np.sin(theta)]) * side
        n = np.array([-d[1], d[0]]) / side * rng.uniform(0.04, 0.12) * side
        c = np.array([cx, cy])
        pts = [c - d - n, c + d - n, c + d + n, c - d + n]
        draw.polygon([tuple(p) for p in pts], fill=255)
    else:
        angles = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 8))))
        radii = rng.uniform(0.3, 0.5, angles.shape) * np.array([w, h]).mean()
        pts = np.stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)], -1)
        draw.polygon([tuple(p) for p in pts], fill=255)
    mask = np.asarray(img) > 127
    base = rng.random(3).astype(np.float32)
    rgb = np.clip(base + 0.25 * (smooth_noise(rng, size, int(rng.integers(2, 10))) - 0.5), 0, 1)
    return Occluder(mask=mask, rgb=rgb.astype(np.float32), kind=kind)
