"""SSD anchors for MediaPipe's palm detector (SsdAnchorsCalculator semantics, numpy).

An anchor is a centre `(cx, cy)` and a size `(w, h)`, all normalised to the detector's
input square ([0, 1], x right, y down). The palm detector regresses its boxes and
keypoints relative to these anchors (`handtex.frontend.palm.decode_palm_detections`).

Rules (mediapipe/calculators/tflite/ssd_anchors_calculator.cc, v0.10.21):
- layer `i`'s feature map is `ceil(input_size / stride_i)` cells each way; anchor centres
  sit at `(cell + anchor_offset) / feature_map_size`;
- consecutive layers with the same stride are merged: their anchors interleave in the
  same cells, in layer order;
- each layer contributes one anchor per aspect ratio plus, when
  `interpolated_scale_aspect_ratio > 0` (the proto's default is 1.0), one more anchor;
- with `fixed_anchor_size` every anchor's `w` and `h` is 1.0 (the scales only matter
  without it; the palm detector sets it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SsdAnchorOptions:
    """The subset of `SsdAnchorsCalculatorOptions` that the palm detector uses.

    Defaults for fields the graph config leaves unset are the proto's
    (ssd_anchors_calculator.proto): `interpolated_scale_aspect_ratio = 1.0`,
    `reduce_boxes_in_lowest_layer = False`, `fixed_anchor_size = False`.
    """

    input_size_width: int
    input_size_height: int
    min_scale: float
    max_scale: float
    strides: tuple[int, ...]
    aspect_ratios: tuple[float, ...] = (1.0,)
    anchor_offset_x: float = 0.5
    anchor_offset_y: float = 0.5
    interpolated_scale_aspect_ratio: float = 1.0
    reduce_boxes_in_lowest_layer: bool = False
    fixed_anchor_size: bool = False


# palm_detection_full's anchors: mediapipe/modules/palm_detection/palm_detection_cpu.pbtxt
# (v0.10.21, SsdAnchorsCalculator node; the tasks' hand_detector_graph.cc sets the same).
PALM_ANCHOR_OPTIONS = SsdAnchorOptions(
    input_size_width=192,
    input_size_height=192,
    min_scale=0.1484375,
    max_scale=0.75,
    strides=(8, 16, 16, 16),
    aspect_ratios=(1.0,),
    anchor_offset_x=0.5,
    anchor_offset_y=0.5,
    fixed_anchor_size=True,
)
PALM_NUM_ANCHORS = 2016  # 24*24*2 (stride 8) + 12*12*6 (three merged stride-16 layers)


def anchor_scale(min_scale: float, max_scale: float, layer: int, num_layers: int) -> float:
    """Scale of layer `layer` of `num_layers`: linear from min_scale to max_scale."""
    if num_layers == 1:
        return (min_scale + max_scale) / 2.0
    return min_scale + (max_scale - min_scale) * layer / (num_layers - 1.0)


def _layer_sizes(options: SsdAnchorOptions, layer: int) -> list[tuple[float, float]]:
    """(w, h) of the anchors one layer adds to each cell, in the calculator's order."""
    n = len(options.strides)
    scale = anchor_scale(options.min_scale, options.max_scale, layer, n)
    if layer == 0 and options.reduce_boxes_in_lowest_layer:
        pairs = [(1.0, 0.1), (2.0, scale), (0.5, scale)]
    else:
        pairs = [(ratio, scale) for ratio in options.aspect_ratios]
        if options.interpolated_scale_aspect_ratio > 0.0:
            # The last layer interpolates towards scale 1.0.
            nxt = (
                1.0
                if layer == n - 1
                else anchor_scale(options.min_scale, options.max_scale, layer + 1, n)
            )
            pairs.append((options.interpolated_scale_aspect_ratio, math.sqrt(scale * nxt)))
    return [(s * math.sqrt(r), s / math.sqrt(r)) for r, s in pairs]


def ssd_anchors(options: SsdAnchorOptions = PALM_ANCHOR_OPTIONS) -> np.ndarray:
    """Anchors (N, 4) as [cx, cy, w, h], normalised to the input square, float32.

    Ordered as the detector's outputs: layer group (same stride), then row y, column x,
    then the anchors of that cell.
    """
    strides = options.strides
    rows: list[np.ndarray] = []
    layer = 0
    while layer < len(strides):
        group_end = layer
        sizes: list[tuple[float, float]] = []
        while group_end < len(strides) and strides[group_end] == strides[layer]:
            sizes.extend(_layer_sizes(options, group_end))
            group_end += 1
        fh = math.ceil(options.input_size_height / strides[layer])
        fw = math.ceil(options.input_size_width / strides[layer])
        cy, cx = np.meshgrid(
            (np.arange(fh) + options.anchor_offset_y) / fh,
            (np.arange(fw) + options.anchor_offset_x) / fw,
            indexing="ij",
        )
        wh = np.ones((len(sizes), 2)) if options.fixed_anchor_size else np.array(sizes)
        centres = np.stack([cx.ravel(), cy.ravel()], axis=-1)  # (cells, 2), row-major
        k = len(sizes)
        block = np.concatenate(
            [np.repeat(centres, k, axis=0), np.tile(wh, (centres.shape[0], 1))], axis=-1
        )
        rows.append(block)
        layer = group_end
    return np.concatenate(rows, axis=0).astype(np.float32)
