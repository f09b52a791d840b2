"""Rotated hand rectangles (MediaPipe's ROIs) and the crops they define, image pixels.

A `RotatedRect` is a centre, a width and a height in image pixels and a rotation in
radians. With the y-down image frame the rotation turns the rectangle *clockwise on
screen* for positive angles: the rectangle's own x axis points along (cos r, sin r) in the
image and its "up" (towards the fingers of an upright hand) along (sin r, -cos r). A point
at offset (u, v) from the centre in the rectangle's own frame lies at
`centre + [[cos r, -sin r], [sin r, cos r]] @ (u, v)` in the image. This is MediaPipe's
NormalizedRect rotation, stated in pixels (LandmarkProjectionCalculator,
DetectionsToRectsCalculator::ComputeRotation).

Rules, from MediaPipe v0.10.21:
- rotation that makes a vector point up: `target - atan2(-(y1 - y0), x1 - x0)`, target 90
  degrees, wrapped to [-pi, pi) (detections_to_rects_calculator.cc);
- palm -> hand: the palm box, rotated by wrist -> middle MCP, then scale 2.6, shift_y -0.5,
  square_long (modules/hand_landmark/palm_detection_detection_to_roi.pbtxt);
- landmarks -> next hand rect: HandLandmarksToRectCalculator (rotation from the wrist to the
  mean of the middle PIP and the index/ring PIP midpoint, then the rotated bounds of 12 of
  the 21 landmarks), then scale 2.0, shift_y -0.1, square_long
  (modules/hand_landmark/hand_landmark_landmarks_to_roi.pbtxt);
- shifts are in units of the rectangle's own width/height along its own axes, applied
  before squaring and scaling (rect_transformation_calculator.cc).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from handtex.frontend.palm import PALM_MIDDLE_MCP, PALM_WRIST

TARGET_ANGLE = math.pi / 2.0  # rotation_vector_target_angle_degrees: 90
PALM_TO_HAND_SCALE = 2.6
PALM_TO_HAND_SHIFT_Y = -0.5
LANDMARKS_TO_HAND_SCALE = 2.0
LANDMARKS_TO_HAND_SHIFT_Y = -0.1
# HandLandmarksToRectCalculator's subset: wrist, thumb CMC/MCP/IP, then MCP and PIP of the
# four fingers (hand_landmarks_to_rect_calculator.cc, kPartialLandmarkIndices).
ROI_LANDMARKS = (0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18)
WRIST, INDEX_PIP, MIDDLE_PIP, RING_PIP = 0, 6, 10, 14


@dataclass(frozen=True)
class RotatedRect:
    """A rotated rectangle in image pixels; see the module docstring for the rotation."""

    cx: float
    cy: float
    width: float
    height: float
    rotation: float = 0.0

    @property
    def centre(self) -> np.ndarray:
        return np.array([self.cx, self.cy])

    def corners(self) -> np.ndarray:
        """(4, 2) image pixels: top-left, top-right, bottom-right, bottom-left of the rect."""
        half = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [self.width / 2, self.height / 2]
        return half @ rotation_matrix(self.rotation).T + self.centre

    def bbox(self) -> np.ndarray:
        """(4,) [x1, y1, x2, y2] of the axis-aligned box around the rectangle."""
        c = self.corners()
        return np.concatenate([c.min(0), c.max(0)])


def rotation_matrix(angle: float) -> np.ndarray:
    """(2, 2) matrix turning rect-frame offsets into image offsets (clockwise on screen)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def normalize_radians(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return angle - 2.0 * math.pi * math.floor((angle + math.pi) / (2.0 * math.pi))


def upright_rotation(start, end, target: float = TARGET_ANGLE) -> float:
    """Rotation of a rect in which the vector start -> end (image pixels) points up."""
    (x0, y0), (x1, y1) = np.asarray(start, float), np.asarray(end, float)
    return normalize_radians(target - math.atan2(-(y1 - y0), x1 - x0))


def transform_rect(
    rect: RotatedRect,
    scale_x: float = 1.0,
    scale_y: float = 1.0,
    shift_x: float = 0.0,
    shift_y: float = 0.0,
    square_long: bool = False,
) -> RotatedRect:
    """RectTransformationCalculator in pixels: shift along the rect's axes, square, scale."""
    shift = rotation_matrix(rect.rotation) @ [rect.width * shift_x, rect.height * shift_y]
    w, h = rect.width, rect.height
    if square_long:
        w = h = max(w, h)
    return RotatedRect(
        rect.cx + float(shift[0]),
        rect.cy + float(shift[1]),
        w * scale_x,
        h * scale_y,
        rect.rotation,
    )


def palm_to_hand_rect(box: np.ndarray, keypoints: np.ndarray) -> RotatedRect:
    """A palm detection (image pixels) -> the hand rect the landmark network is given.

    Args:
        box: (4,) [x1, y1, x2, y2]; keypoints: (7, 2) the palm keypoints.
    """
    x1, y1, x2, y2 = (float(v) for v in box)
    rotation = upright_rotation(keypoints[PALM_WRIST], keypoints[PALM_MIDDLE_MCP])
    palm = RotatedRect((x1 + x2) / 2.0, (y1 + y2) / 2.0, x2 - x1, y2 - y1, rotation)
    return transform_rect(
        palm,
        PALM_TO_HAND_SCALE,
        PALM_TO_HAND_SCALE,
        shift_y=PALM_TO_HAND_SHIFT_Y,
        square_long=True,
    )


def landmarks_rotation(keypoints: np.ndarray) -> float:
    """Rotation making wrist -> (middle PIP + (index PIP + ring PIP) / 2) / 2 point up."""
    k = np.asarray(keypoints, float)
    end = (k[MIDDLE_PIP] + (k[INDEX_PIP] + k[RING_PIP]) / 2.0) / 2.0
    return upright_rotation(k[WRIST], end)


def landmarks_to_rect(keypoints: np.ndarray) -> RotatedRect:
    """HandLandmarksToRectCalculator: the tight rotated box of the ROI landmarks.

    Args:
        keypoints: (21, 2) image pixels, MediaPipe order.
    """
    rotation = landmarks_rotation(keypoints)
    pts = np.asarray(keypoints, float)[list(ROI_LANDMARKS)]
    mid = (pts.min(0) + pts.max(0)) / 2.0
    rot = rotation_matrix(rotation)
    local = (pts - mid) @ rot  # image offsets -> rect frame (rot is orthonormal)
    lo, hi = local.min(0), local.max(0)
    centre = mid + rot @ ((lo + hi) / 2.0)
    return RotatedRect(float(centre[0]), float(centre[1]), *(float(v) for v in hi - lo), rotation)


def landmarks_to_hand_rect(keypoints: np.ndarray) -> RotatedRect:
    """Landmarks (21, 2) image pixels -> the next pass's hand rect (upright, x2, shifted)."""
    return transform_rect(
        landmarks_to_rect(keypoints),
        LANDMARKS_TO_HAND_SCALE,
        LANDMARKS_TO_HAND_SCALE,
        shift_y=LANDMARKS_TO_HAND_SHIFT_Y,
        square_long=True,
    )


def bbox_to_rect(bbox, scale: float = 1.4, rotation: float = 0.0) -> RotatedRect:
    """An axis-aligned hand box [x1, y1, x2, y2] -> a square rect `scale` x its longer side."""
    x1, y1, x2, y2 = (float(v) for v in np.asarray(bbox).reshape(4))
    side = scale * max(x2 - x1, y2 - y1)
    return RotatedRect((x1 + x2) / 2.0, (y1 + y2) / 2.0, side, side, rotation)


def rotate_rect(rect: RotatedRect, angle: float) -> RotatedRect:
    """The same rect turned by `angle` more (clockwise on screen), rotation kept wrapped."""
    return replace(rect, rotation=normalize_radians(rect.rotation + angle))


def rect_to_crop_matrix(rect: RotatedRect, size: int, flip: bool = False) -> np.ndarray:
    """Affine (2, 3) from image pixels to a `size` x `size` crop of the rect, upright.

    The rect's corners map to the crop's corners (top-left to (0, 0)), so the crop shows the
    rect turned back by its rotation. `flip` mirrors the crop left-right as well (a crop of
    the mirrored photo); `handtex.camera.warp_crop` makes the crop from the matrix.
    """
    frame = rotation_matrix(rect.rotation).T  # image offsets -> rect frame
    scale = np.diag([size / rect.width, size / rect.height])
    if flip:
        scale[0, 0] = -scale[0, 0]
    linear = scale @ frame
    shift = np.full(2, size / 2.0) - linear @ rect.centre
    return np.concatenate([linear, shift[:, None]], axis=1)
