"""Contact sheets of samples: crops with their keypoints (visible vs occluded) drawn."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image

from handtex.draw import draw_skeleton
from training.data.sample import HandSample

VISIBLE = (40, 230, 60)
OCCLUDED = (235, 40, 40)


def draw_keypoints(sample: HandSample, radius: float = 2.5) -> Image.Image:
    """The sample's crop with its skeleton; green = visible, red = occluded."""
    img = Image.fromarray(sample.image).convert("RGB")
    colours = [VISIBLE if vis else OCCLUDED for vis in sample.keypoint_visible]
    return draw_skeleton(img, sample.keypoints_2d[:, :2], radius=radius, colours=colours)


def contact_sheet(samples: Sequence[HandSample], columns: int = 6, texture: bool = True):
    """Grid of crops with keypoints; with `texture`, each crop's GT UV texture beneath it."""
    tiles = []
    for s in samples:
        tile = np.asarray(draw_keypoints(s))
        if texture and s.texture is not None:
            tex = Image.fromarray((s.texture * 255).round().astype(np.uint8))
            tex = np.asarray(tex.resize((tile.shape[1], tile.shape[1])))
            tile = np.concatenate([tile, tex], axis=0)
        tiles.append(tile)
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // columns)
    sheet = np.full((rows * h, columns * w, 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = t
    return Image.fromarray(sheet)
