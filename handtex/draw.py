"""Hands drawn on photos for people to look at: keypoint skeletons, boxes, labels (PIL).

Coordinates are image pixels (x right, y down, pixel centres at +0.5, as everywhere); PIL's
drawing puts integer coordinates on pixel corners, a sub-pixel difference nobody sees.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

from handtex.skeleton import OPENPOSE_BONES

BONE = (255, 255, 255)
# One colour per finger (thumb, index, middle, ring, pinky), so a swapped finger shows.
FINGER_COLOURS = ((230, 60, 50), (240, 180, 30), (60, 200, 70), (40, 150, 230), (180, 70, 220))


def draw_skeleton(
    image: Image.Image,
    keypoints: np.ndarray,
    radius: float = 2.5,
    width: int = 1,
    colours: Sequence[tuple[int, int, int]] | None = None,
    bone: tuple[int, int, int] = BONE,
) -> Image.Image:
    """Draw (21, 2) OpenPose-order keypoints on `image` in place (and return it).

    Args:
        keypoints: a NaN keypoint (e.g. one not annotated) is skipped with its bones.
        colours: one RGB per keypoint; default: the wrist white, each finger its colour.
    """
    kp = np.asarray(keypoints, np.float64)[:, :2]
    ok = np.isfinite(kp).all(1)
    if colours is None:
        colours = [BONE] + [FINGER_COLOURS[i // 4] for i in range(20)]
    draw = ImageDraw.Draw(image)
    for a, b in OPENPOSE_BONES:
        if ok[a] and ok[b]:
            draw.line([tuple(kp[a]), tuple(kp[b])], fill=bone, width=width)
    for (x, y), colour, valid in zip(kp, colours, ok, strict=True):
        if valid:
            draw.ellipse([x - radius, y - radius, x + radius, y + radius], fill=tuple(colour))
    return image


def draw_box(
    image: Image.Image,
    box: Sequence[float],
    colour: tuple[int, int, int],
    label: str | None = None,
    width: int = 2,
) -> Image.Image:
    """Draw an axis-aligned box (x1, y1, x2, y2) and an optional label above it, in place."""
    draw = ImageDraw.Draw(image)
    x1, y1, x2, y2 = (float(v) for v in box)
    draw.rectangle([x1, y1, x2, y2], outline=colour, width=width)
    if label:
        top = max(0.0, y1 - 12)
        draw.rectangle([x1, top, x1 + 6 * len(label) + 4, top + 11], fill=colour)
        draw.text((x1 + 2, top), label, fill=(0, 0, 0))
    return image


def draw_polygon(
    image: Image.Image, corners: np.ndarray, colour: tuple[int, int, int], width: int = 2
) -> Image.Image:
    """Draw a closed polygon through (N, 2) corners (e.g. a rotated hand rect), in place."""
    pts = [tuple(map(float, c)) for c in np.asarray(corners)[:, :2]]
    ImageDraw.Draw(image).line(pts + pts[:1], fill=colour, width=width)
    return image
