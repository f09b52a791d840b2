"""MediaPipe palm detector: the letterboxed input and the decoding of its raw outputs.

The detector (`palm_detection_full`) sees the whole photo fitted into a 192 x 192 square
with its aspect ratio kept and black padding, the photo centred. It predicts, for each of
the 2016 SSD anchors (`handtex.frontend.anchors`), a palm box and 7 palm keypoints as
offsets in input pixels, and one score logit.

Conventions: image and input pixels as everywhere in handtex (x right, y down, origin at
the top-left corner, pixel centres at +0.5); boxes are `[x1, y1, x2, y2]`. "Normalised"
means divided by the input size (192), the frame in which MediaPipe decodes and runs NMS.

Options from mediapipe/modules/palm_detection/palm_detection_cpu.pbtxt (v0.10.21):
ImageToTensorCalculator (192 x 192, keep_aspect_ratio, BORDER_ZERO, float range [0, 1] --
the scaling lives inside our ONNX graph, which takes uint8) and
TensorsToDetectionsCalculator (num_boxes 2016, num_coords 18, box_coord_offset 0,
keypoint_coord_offset 4, num_keypoints 7, reverse_output_order -> x before y,
x/y/w/h_scale 192, sigmoid_score with score_clipping_thresh 100, min_score_thresh 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handtex.camera import apply_affine, warp_crop

PALM_INPUT_SIZE = 192
PALM_NUM_KEYPOINTS = 7
# Palm keypoints the hand box uses (palm_detection_detection_to_roi.pbtxt's comments).
PALM_WRIST = 0  # centre of the wrist
PALM_MIDDLE_MCP = 2  # MCP joint of the middle finger
BOX_SCALE = 192.0  # x_scale = y_scale = w_scale = h_scale
SCORE_CLIPPING = 100.0
MIN_SCORE = 0.5


@dataclass
class PalmDetections:
    """Palm detections in one frame (the caller's docstring says which).

    boxes: (N, 4) [x1, y1, x2, y2]; keypoints: (N, 7, 2) [x, y]; scores: (N,) in [0, 1].
    """

    boxes: np.ndarray
    keypoints: np.ndarray
    scores: np.ndarray

    def __len__(self) -> int:
        return int(self.scores.shape[0])

    def take(self, index) -> PalmDetections:
        """The detections at `index` (an int array or a boolean mask)."""
        return PalmDetections(self.boxes[index], self.keypoints[index], self.scores[index])

    def transformed(self, matrix: np.ndarray) -> PalmDetections:
        """The detections carried by an affine (2, 3) that scales, shifts or mirrors the axes.

        Boxes map corner by corner (then re-ordered, for a mirror), so a rotation would not
        keep them boxes.
        """
        corners = apply_affine(matrix, self.boxes.reshape(-1, 2, 2))
        boxes = np.concatenate([corners.min(1), corners.max(1)], axis=-1)
        return PalmDetections(boxes, apply_affine(matrix, self.keypoints), self.scores.copy())

    @staticmethod
    def concatenate(parts: list[PalmDetections]) -> PalmDetections:
        return PalmDetections(
            np.concatenate([p.boxes for p in parts]),
            np.concatenate([p.keypoints for p in parts]),
            np.concatenate([p.scores for p in parts]),
        )


def letterbox_matrix(width: int, height: int, size: int = PALM_INPUT_SIZE) -> np.ndarray:
    """Affine (2, 3) from image pixels to the letterboxed `size` x `size` input.

    The image's longer side fills the square and the image is centred, padding split
    evenly on both sides (ImageToTensorCalculator's keep_aspect_ratio, PadRoi).
    """
    k = size / float(max(width, height))
    pad_x = (size - k * width) / 2.0
    pad_y = (size - k * height) / 2.0
    return np.array([[k, 0.0, pad_x], [0.0, k, pad_y]])


def letterbox(image: np.ndarray, size: int = PALM_INPUT_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) uint8 image -> ((size, size, 3) uint8 input, (2, 3) image->input affine).

    The padding is black (the graph's BORDER_ZERO).
    """
    matrix = letterbox_matrix(image.shape[1], image.shape[0], size)
    return warp_crop(image, matrix, size), matrix


def sigmoid_scores(logits: np.ndarray, clip: float = SCORE_CLIPPING) -> np.ndarray:
    """Score logits (...) -> probabilities (...), logits clipped to [-clip, clip] first."""
    z = np.clip(np.asarray(logits, dtype=np.float64), -clip, clip)
    return 1.0 / (1.0 + np.exp(-z))


def decode_palm_detections(
    box_regressors: np.ndarray,
    score_logits: np.ndarray,
    anchors: np.ndarray,
    min_score: float = MIN_SCORE,
    scale: float = BOX_SCALE,
    num_keypoints: int = PALM_NUM_KEYPOINTS,
) -> PalmDetections:
    """One image's raw detector outputs -> its palm detections, normalised input frame.

    The same SSD decoding serves MediaPipe's pose detector (`handtex.frontend.pose`: its own
    anchors, `scale` and `num_keypoints`).

    Args:
        box_regressors: (2016, 18) per anchor [dx, dy, w, h, then 7 x (dx, dy)], input
            pixels relative to the anchor centre.
        score_logits: (2016,) or (2016, 1) logits.
        anchors: (2016, 4) [cx, cy, w, h] normalised (`ssd_anchors()`).
    Returns:
        The detections whose score is at least `min_score`, in anchor order, with boxes
        and keypoints normalised to the input square. Boxes with a negative or NaN size
        are dropped, as MediaPipe does.
    """
    num_anchors = len(anchors)
    logits = np.asarray(score_logits).reshape(num_anchors)
    # Only the anchors that score, a few of 2016, are decoded (the same arithmetic on fewer
    # rows): those whose logit reaches min_score's, less a margin for rounding, then exactly.
    floor = math.log(min_score / (1.0 - min_score)) - 1e-3 if 0.0 < min_score < 1.0 else -np.inf
    candidates = np.flatnonzero(logits >= floor)
    scores = sigmoid_scores(logits.take(candidates))
    scoring = scores >= min_score
    candidates, scores = candidates[scoring], scores[scoring]
    raw = np.asarray(box_regressors).reshape(num_anchors, -1).take(candidates, axis=0)
    raw = raw.astype(np.float64)
    a = np.asarray(anchors, dtype=np.float64).take(candidates, axis=0)
    anchor_xy, anchor_wh = a[:, None, :2], a[:, None, 2:]
    centre = raw[:, None, 0:2] / scale * anchor_wh + anchor_xy  # (N, 1, 2)
    size = raw[:, None, 2:4] / scale * anchor_wh
    boxes = np.concatenate([centre - size / 2.0, centre + size / 2.0], axis=1).reshape(-1, 4)
    offsets = raw[:, 4 : 4 + 2 * num_keypoints].reshape(-1, num_keypoints, 2)
    keypoints = offsets / scale * anchor_wh + anchor_xy
    with np.errstate(invalid="ignore"):
        keep = (size[:, 0, 0] >= 0.0) & (size[:, 0, 1] >= 0.0)
    return PalmDetections(boxes, keypoints, scores).take(np.flatnonzero(keep))
