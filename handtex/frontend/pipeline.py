"""The real-photo front end: palm detector -> hand rects -> landmark network, two passes.

`HandFrontEnd` glues the numpy rules of this package around two network callables (the
service and the benchmark wrap onnxruntime sessions; tests pass fakes):

- `palm_model(images)`: uint8 (B, 192, 192, 3) RGB -> (box_regressors (B, 2016, 18),
  score_logits (B, 2016) or (B, 2016, 1));
- `landmark_model(images)`: uint8 (B, 224, 224, 3) RGB -> dict with `landmarks`
  (B, 21, 3) crop pixels, `presence` (B,), `handedness` (B,), `world_landmarks` (B, 21, 3).

Two paths:
- `detect_hands(image)`: MediaPipe's own chain (palm -> hand rect -> landmarks), then a
  second landmark pass on the upright rect from the first pass's landmarks. One detector
  call, then two landmark calls of one crop per detected hand each.
- `landmarks_in_box(image, bbox)`: the caller's axis-aligned hand box. The first pass tries
  several crop rotations (and the mirrored photo), all in one landmark call; the upright
  second pass re-crops from the best first passes (one more call) and the hand with the
  highest presence wins. `FrontEndSettings` says how many crops each step runs.

Every call batches its crops: the landmark network costs about 5 ms per crop at B = 1.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from handtex.camera import apply_affine, invert_affine, warp_crop
from handtex.frontend.anchors import ssd_anchors
from handtex.frontend.landmarks import (
    LANDMARK_INPUT_SIZE,
    PRESENCE_THRESHOLD,
    landmarks_to_image,
    right_hand_score,
    world_landmarks_to_image,
)
from handtex.frontend.nms import NMS_IOU_THRESHOLD, box_iou, weighted_nms
from handtex.frontend.palm import (
    MIN_SCORE,
    PALM_INPUT_SIZE,
    PalmDetections,
    decode_palm_detections,
    letterbox,
)
from handtex.frontend.roi import (
    RotatedRect,
    bbox_to_rect,
    landmarks_to_hand_rect,
    palm_to_hand_rect,
    rect_to_crop_matrix,
)

log = logging.getLogger(__name__)

MIN_RECT_SIDE = 4.0  # pixels; a landmark rect smaller than this is not a hand

PalmModel = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
LandmarkModel = Callable[[np.ndarray], dict[str, np.ndarray]]


@dataclass(frozen=True)
class FrontEndSettings:
    """Knobs of the two paths; defaults measured on real photos (see the module docstring).

    box_scale: crop side / longer side of a given box (first pass).
    box_rotations_deg: first-pass crop rotations for a given box (clockwise on screen).
    mirror_trial: also run the first pass on the mirrored crops of a given box.
    box_second_passes: how many of the best first passes (by presence) get an upright
        second pass; 0 keeps the best first pass as it is.
    min_detection_score, nms_iou: the palm detector's thresholds (palm_detection_cpu.pbtxt).
    presence_threshold: a detected hand is kept above it (hand_landmark_cpu.pbtxt).
    max_hands: detections that get landmark crops, best first.
    duplicate_iou: two detected hands whose keypoint boxes overlap more are one hand.
    """

    box_scale: float = 1.4
    box_rotations_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    mirror_trial: bool = True
    box_second_passes: int = 1
    min_detection_score: float = MIN_SCORE
    nms_iou: float = NMS_IOU_THRESHOLD
    presence_threshold: float = PRESENCE_THRESHOLD
    max_hands: int = 4
    duplicate_iou: float = 0.5

    def box_first_pass_crops(self) -> int:
        return len(self.box_rotations_deg) * (2 if self.mirror_trial else 1)

    def box_crops(self) -> int:
        """Landmark crops `landmarks_in_box` runs in all."""
        first = self.box_first_pass_crops()
        return first + min(self.box_second_passes, first)


@dataclass
class Hand:
    """One hand in a photo, image pixels unless said.

    keypoints: (21, 2) the landmark network's keypoints, MediaPipe/OpenPose order.
    landmarks: (21, 3) the same with MediaPipe's relative depth z (image-pixel scale / 0.4).
    world_landmarks: (21, 3) metric, hand-centred, in the image's axes (x right, y down).
    presence: probability that the final crop holds a hand.
    right_score: probability of a right hand (handedness, for the unmirrored photo).
    side: "right" or "left" -- the caller's when given, else from `right_score`.
    rect: the final landmark crop's rotated rect; mirrored: whether that crop was mirrored.
    detection_box, detection_score: the palm detection behind the hand (None for a given box).
    """

    keypoints: np.ndarray
    landmarks: np.ndarray
    world_landmarks: np.ndarray
    presence: float
    right_score: float
    side: str
    rect: RotatedRect
    mirrored: bool = False
    detection_box: np.ndarray | None = None
    detection_score: float | None = None
    crops: int = field(default=0, repr=False)  # landmark crops spent on this hand

    @property
    def handedness_score(self) -> float:
        """Confidence of `side` as the network sees it (1 - right_score for "left")."""
        return self.right_score if self.side == "right" else 1.0 - self.right_score

    @property
    def bbox(self) -> np.ndarray:
        """(4,) [x1, y1, x2, y2] tight around the 21 keypoints."""
        return np.concatenate([self.keypoints.min(0), self.keypoints.max(0)])


@dataclass
class _Crop:
    rect: RotatedRect
    mirrored: bool
    landmarks: np.ndarray  # (21, 3) image pixels
    world: np.ndarray  # (21, 3)
    presence: float
    right_score: float


class HandFrontEnd:
    """MediaPipe's hand front end over two network callables (see the module docstring)."""

    def __init__(
        self,
        palm_model: PalmModel | None,
        landmark_model: LandmarkModel,
        settings: FrontEndSettings | None = None,
    ) -> None:
        self.palm_model = palm_model
        self.landmark_model = landmark_model
        self.settings = settings or FrontEndSettings()
        self.anchors = ssd_anchors()

    # -- detector -------------------------------------------------------------------------
    def detect_palms(self, image: np.ndarray) -> PalmDetections:
        """Palm detections in image pixels, best first, after weighted NMS.

        Args:
            image: (H, W, 3) uint8 RGB.
        """
        if self.palm_model is None:
            raise ValueError("this front end has no palm model")
        tensor, matrix = letterbox(image, PALM_INPUT_SIZE)
        box_regressors, score_logits = self.palm_model(tensor[None])
        s = self.settings
        det = decode_palm_detections(
            np.asarray(box_regressors)[0], np.asarray(score_logits)[0], self.anchors,
            min_score=s.min_detection_score,
        )  # fmt: skip
        det = weighted_nms(det, s.nms_iou)
        # Normalised input -> input pixels -> image pixels.
        to_image = invert_affine(matrix)
        to_image[:, :2] *= PALM_INPUT_SIZE
        return det.transformed(to_image)

    def detect_hands(self, image: np.ndarray, side: str | None = None) -> list[Hand]:
        """Every hand the detector finds, by decreasing presence.

        Args:
            image: (H, W, 3) uint8 RGB.
            side: "right"/"left" to impose a side on every hand, None to take the network's.
        """
        _check_side(side)
        palms = self.detect_palms(image)
        palms = palms.take(np.arange(min(len(palms), self.settings.max_hands)))
        if not len(palms):
            return []
        rects = [palm_to_hand_rect(b, k) for b, k in zip(palms.boxes, palms.keypoints, strict=True)]
        first = self._landmarks(image, rects, [False] * len(rects))
        second = self._landmarks(image, [_next_rect(c) for c in first], [False] * len(first))
        hands = [
            self._hand(c, side, 2, palms.boxes[i], float(palms.scores[i]))
            for i, c in enumerate(second)
            if c.presence > self.settings.presence_threshold
        ]
        return self._drop_duplicates(hands)

    # -- given box ------------------------------------------------------------------------
    def landmarks_in_box(self, image: np.ndarray, bbox, side: str | None = None) -> Hand:
        """The hand in an axis-aligned box [x1, y1, x2, y2] (image pixels).

        First pass: one crop per rotation in `box_rotations_deg` (x2 with `mirror_trial`),
        one landmark call; second pass: the `box_second_passes` best first passes re-cropped
        upright from their own keypoints, one more call. The crop with the highest presence
        wins. The hand is returned even when its presence is low: the caller said it is there.
        """
        _check_side(side)
        s = self.settings
        flips = [False, True] if s.mirror_trial else [False]
        rects, mirrored = [], []
        for flip in flips:
            for deg in s.box_rotations_deg:
                rects.append(bbox_to_rect(bbox, s.box_scale, math.radians(deg)))
                mirrored.append(flip)
        first = self._landmarks(image, rects, mirrored)
        n_second = min(s.box_second_passes, len(first))
        crops = len(first) + n_second
        if n_second == 0:
            best = max(first, key=lambda c: c.presence)
            return self._hand(best, side, crops)
        order = np.argsort([-c.presence for c in first], kind="stable")[:n_second]
        chosen = [first[i] for i in order]
        second = self._landmarks(
            image,
            [_next_rect(c) for c in chosen],
            [c.mirrored for c in chosen],
        )
        best = max(second, key=lambda c: c.presence)
        return self._hand(best, side, crops)

    # -- shared ---------------------------------------------------------------------------
    def _landmarks(
        self, image: np.ndarray, rects: Sequence[RotatedRect], mirrored: Sequence[bool]
    ) -> list[_Crop]:
        """One batched landmark call over the crops of `rects` -> outputs in image pixels."""
        size = LANDMARK_INPUT_SIZE
        matrices = [rect_to_crop_matrix(r, size, f) for r, f in zip(rects, mirrored, strict=True)]
        batch = np.stack([warp_crop(image, m, size) for m in matrices])
        out = self.landmark_model(batch)
        lm = np.asarray(out["landmarks"], dtype=np.float64).reshape(len(rects), -1, 3)
        world = np.asarray(out["world_landmarks"], dtype=np.float64).reshape(len(rects), -1, 3)
        presence = np.asarray(out["presence"], dtype=np.float64).reshape(-1)
        right = right_hand_score(np.asarray(out["handedness"]).reshape(-1), list(mirrored))
        return [
            _Crop(
                rects[i],
                bool(mirrored[i]),
                landmarks_to_image(lm[i], matrices[i]),
                world_landmarks_to_image(world[i], matrices[i]),
                float(presence[i]),
                float(right[i]),
            )  # fmt: skip
            for i in range(len(rects))
        ]

    @staticmethod
    def _hand(
        crop: _Crop, side: str | None, crops: int, box=None, score: float | None = None
    ) -> Hand:
        return Hand(
            keypoints=crop.landmarks[:, :2].copy(),
            landmarks=crop.landmarks,
            world_landmarks=crop.world,
            presence=crop.presence,
            right_score=crop.right_score,
            side=side or ("right" if crop.right_score >= 0.5 else "left"),
            rect=crop.rect,
            mirrored=crop.mirrored,
            detection_box=None if box is None else np.asarray(box, dtype=np.float64),
            detection_score=score,
            crops=crops,
        )

    def _drop_duplicates(self, hands: list[Hand]) -> list[Hand]:
        """Most present first; a hand whose keypoint box overlaps a kept one is dropped.

        Two palm detections of one hand (e.g. palm and back, or two fists) converge on the
        same keypoints after the landmark passes.
        """
        kept: list[Hand] = []
        for hand in sorted(hands, key=lambda h: -h.presence):
            if kept and box_iou(hand.bbox, np.stack([k.bbox for k in kept])).max() > (
                self.settings.duplicate_iou
            ):
                log.debug("dropped a duplicate hand at %s", hand.bbox.round(1).tolist())
                continue
            kept.append(hand)
        return kept


def _check_side(side: str | None) -> None:
    if side not in (None, "right", "left"):
        raise ValueError(f"side must be 'right', 'left' or None, not {side!r}")


def _next_rect(crop: _Crop) -> RotatedRect:
    """The upright rect from a crop's landmarks, or the crop's own rect when degenerate.

    A crop without a hand can put its landmarks on one spot (a zero-size rect).
    """
    rect = landmarks_to_hand_rect(crop.landmarks[:, :2])
    values = (rect.cx, rect.cy, rect.width, rect.height, rect.rotation)
    if not all(map(math.isfinite, values)) or min(rect.width, rect.height) < MIN_RECT_SIDE:
        return crop.rect
    return rect


def keypoints_in_crop(hand: Hand, size: int = LANDMARK_INPUT_SIZE) -> np.ndarray:
    """A hand's keypoints (21, 2) in the pixels of its final crop (for drawing, debugging)."""
    return apply_affine(rect_to_crop_matrix(hand.rect, size, hand.mirrored), hand.keypoints)
