"""The real-photo front end: palm detector -> hand rects -> landmark network, two passes.

`HandFrontEnd` glues the numpy rules of this package around two network callables (the
service and the benchmark wrap onnxruntime sessions; tests pass fakes):

- `palm_model(images)`: uint8 (B, 192, 192, 3) RGB -> (box_regressors (B, 2016, 18),
  score_logits (B, 2016) or (B, 2016, 1));
- `landmark_model(images)`: uint8 (B, 224, 224, 3) RGB -> dict with `landmarks`
  (B, 21, 3) crop pixels, `presence` (B,), `handedness` (B,), `world_landmarks` (B, 21, 3).

Two paths, each network call batched:
- `detect_hands(image)`: MediaPipe's chain (letterboxed photo -> palms -> hand rects ->
  landmarks), then a second landmark pass on the upright rect from the first pass's
  landmarks, cropped plain and mirrored, the more present kept. One detector call (B = 1),
  then two landmark calls: 1 + 2 crops per candidate palm (at most `max_hands`).
- `landmarks_in_box(image, bbox)`: the caller's axis-aligned hand box. First pass: the box
  at 0, 90, 180 and 270 degrees in one call; second pass: the most present first pass
  re-cropped upright from its own keypoints, plain and mirrored, in one more call; the
  more present wins. 6 crops.

Why these defaults: four rotations keep the score at every quarter turn of the photo, and
the mirrored trial is test-time augmentation (the network is not equally sure of both
chiralities); a low detector threshold finds every hand because each candidate must also
pass the landmark network's presence (DETECTION_CANDIDATE_SCORE). Figures:
bench/results/measured_defaults.md, and today's in bench/results/real.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from PIL import Image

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
    PALM_INPUT_SIZE,
    PalmDetections,
    decode_palm_detections,
    letterbox_matrix,
)
from handtex.frontend.roi import (
    RotatedRect,
    bbox_to_rect,
    landmarks_to_hand_rect,
    palm_to_hand_rect,
    rect_to_crop_matrix,
)

log = logging.getLogger(__name__)

# Lower than MediaPipe's MIN_SCORE (0.5): see the module docstring.
DETECTION_CANDIDATE_SCORE = 0.2
MIN_RECT_SIDE = 4.0  # pixels; a landmark rect smaller than this is not a hand

# (H, W, 3) uint8 RGB array, or the same photo as an RGB PIL image.
ImageLike = np.ndarray | Image.Image
PalmModel = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
LandmarkModel = Callable[[np.ndarray], dict[str, np.ndarray]]


@dataclass(frozen=True)
class FrontEndSettings:
    """Knobs of the two paths; defaults chosen on real photos (the module docstring).

    box_scale: crop side / longer side of a given box (first pass).
    box_rotations_deg: first-pass crop rotations for a given box (clockwise on screen).
    mirror_first_pass: also run the first pass on the mirrored crops of a given box.
    box_second_passes: how many of the best first passes (by presence) get an upright
        second pass; 0 keeps the best first pass as it is.
    mirror_second_pass: each second pass crops its upright rect both plain and mirrored
        (else with the mirroring of the first pass it comes from).
    detector_mirror: the detector also sees the mirrored photo.
    detector_tiles: n > 1 adds an n x n grid of overlapping square tiles of the photo, for
        small hands (each tile 1.5 / n of the photo's longer side). All views go through one
        detector call and one NMS.
    min_detection_score: palm candidates kept before NMS. MediaPipe's 0.5 misses hands
        that its landmark network then finds; candidates are verified by presence anyway.
    nms_iou: the palm detector's NMS threshold (palm_detection_cpu.pbtxt).
    presence_threshold: a detected hand is kept above it (hand_landmark_cpu.pbtxt).
    max_hands: detections that get landmark crops, best first.
    duplicate_iou: two detected hands whose keypoint boxes overlap more are one hand.
    """

    box_scale: float = 1.4
    box_rotations_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    mirror_first_pass: bool = False
    box_second_passes: int = 1
    mirror_second_pass: bool = True
    detector_mirror: bool = False
    detector_tiles: int = 1
    min_detection_score: float = DETECTION_CANDIDATE_SCORE
    nms_iou: float = NMS_IOU_THRESHOLD
    presence_threshold: float = PRESENCE_THRESHOLD
    max_hands: int = 4
    duplicate_iou: float = 0.5

    def box_first_pass_crops(self) -> int:
        return len(self.box_rotations_deg) * (2 if self.mirror_first_pass else 1)

    def box_second_pass_crops(self) -> int:
        n = min(self.box_second_passes, self.box_first_pass_crops())
        return n * (2 if self.mirror_second_pass else 1)

    def box_crops(self) -> int:
        """Landmark crops `landmarks_in_box` runs in all."""
        return self.box_first_pass_crops() + self.box_second_pass_crops()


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
    crop_landmarks (C, 21, 3), crop_world (C, 21, 3), crop_presence (C,): every landmark crop
    read for this hand (both passes, the kept one included), for callers that combine them
    (the fit fuses their world landmarks, `handtex.fit_correction`).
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
    crop_landmarks: np.ndarray | None = field(default=None, repr=False)
    crop_world: np.ndarray | None = field(default=None, repr=False)
    crop_presence: np.ndarray | None = field(default=None, repr=False)

    @property
    def handedness_score(self) -> float:
        """Confidence of `side` as the network sees it (1 - right_score for "left")."""
        return self.side_score(self.side)

    def side_score(self, side: str) -> float:
        """The network's probability that this is a `side` ("right" or "left") hand."""
        return self.right_score if side == "right" else 1.0 - self.right_score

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
    def detect_palms(self, image: ImageLike) -> PalmDetections:
        """Palm detections in image pixels, best first, after weighted NMS.

        Args:
            image: (H, W, 3) uint8 RGB (or an RGB PIL image).
        """
        if self.palm_model is None:
            raise ValueError("this front end has no palm model")
        s = self.settings
        photo = _as_array(image)
        views = detector_views(photo.shape[1], photo.shape[0], s.detector_mirror, s.detector_tiles)
        batch = np.empty(
            (len(views), PALM_INPUT_SIZE, PALM_INPUT_SIZE, *photo.shape[2:]), photo.dtype
        )
        warp_crop(photo, views[0], PALM_INPUT_SIZE, out=batch[0])
        if s.detector_mirror:  # views[1]: the letterboxed view mirrored, i.e. flipped (tested)
            _flip_into(batch[0], batch[1])
        for i in range(2 if s.detector_mirror else 1, len(views)):
            warp_crop(photo, views[i], PALM_INPUT_SIZE, out=batch[i])
        box_regressors, score_logits = self.palm_model(batch)
        parts = []
        for i, view in enumerate(views):
            det = decode_palm_detections(
                np.asarray(box_regressors)[i],
                np.asarray(score_logits)[i],
                self.anchors,
                min_score=s.min_detection_score,
            )
            # Normalised input -> input pixels -> image pixels.
            to_image = invert_affine(view)
            to_image[:, :2] *= PALM_INPUT_SIZE
            parts.append(det.transformed(to_image))
        # IoU does not change under the views' scale and shift, so NMS in image pixels is
        # MediaPipe's NMS in its normalised frame.
        return weighted_nms(PalmDetections.concatenate(parts), s.nms_iou)

    def detect_hands(self, image: ImageLike, side: str | None = None) -> list[Hand]:
        """Every hand the detector finds, by decreasing presence.

        Args:
            image: (H, W, 3) uint8 RGB (or an RGB PIL image).
            side: "right"/"left" to impose a side on every hand, None to take the network's.
        """
        _check_side(side)
        image = _as_array(image)
        palms = self.detect_palms(image)
        palms = palms.take(np.arange(min(len(palms), self.settings.max_hands)))
        if not len(palms):
            return []
        rects = [palm_to_hand_rect(b, k) for b, k in zip(palms.boxes, palms.keypoints, strict=True)]
        first = self._landmarks(image, rects, [False] * len(rects))
        flips = (False, True) if self.settings.mirror_second_pass else (False,)
        upright = [_next_rect(c) for c in first]
        second = self._landmarks(
            image, [r for r in upright for _ in flips], [f for _ in first for f in flips]
        )
        per_hand = len(flips)
        hands = []
        for i in range(len(first)):
            best = max(second[i * per_hand : (i + 1) * per_hand], key=lambda c: c.presence)
            if best.presence > self.settings.presence_threshold:
                own = [first[i], *second[i * per_hand : (i + 1) * per_hand]]
                hands.append(
                    self._hand(best, side, 1 + per_hand, palms.boxes[i], palms.scores[i], own)
                )
        return self._drop_duplicates(hands)

    # -- given box ------------------------------------------------------------------------
    def landmarks_in_box(self, image: ImageLike, bbox, side: str | None = None) -> Hand:
        """The hand in an axis-aligned box [x1, y1, x2, y2] (image pixels).

        First pass: one crop per rotation in `box_rotations_deg` (x2 with
        `mirror_first_pass`), one landmark call; second pass: the `box_second_passes` best
        first passes re-cropped upright from their own keypoints (plain and mirrored with
        `mirror_second_pass`), one more call. The second-pass crop with the highest presence
        wins. The hand is returned even when its presence is low: the caller said it is there.
        """
        _check_side(side)
        image = _as_array(image)
        s = self.settings
        flips = [False, True] if s.mirror_first_pass else [False]
        rects, mirrored = [], []
        for flip in flips:
            for deg in s.box_rotations_deg:
                rects.append(bbox_to_rect(bbox, s.box_scale, math.radians(deg)))
                mirrored.append(flip)
        first = self._landmarks(image, rects, mirrored)
        crops = s.box_crops()
        n_second = min(s.box_second_passes, len(first))
        if n_second == 0:
            return self._hand(max(first, key=lambda c: c.presence), side, crops, readings=first)
        order = np.argsort([-c.presence for c in first], kind="stable")[:n_second]
        upright = [_next_rect(first[i]) for i in order]
        rects, mirrored = [], []
        for i, rect in zip(order, upright, strict=True):
            for flip in (False, True) if s.mirror_second_pass else (first[i].mirrored,):
                rects.append(rect)
                mirrored.append(flip)
        second = self._landmarks(image, rects, mirrored)
        best = max(second, key=lambda c: c.presence)
        return self._hand(best, side, crops, readings=[*first, *second])

    # -- video ----------------------------------------------------------------------------
    def track_hands(
        self, image: ImageLike, previous: Sequence[Hand], side: str | None = None
    ) -> list[Hand]:
        """MediaPipe's tracking step: each hand of the previous video frame read again in the
        upright rect of its own keypoints (`landmarks_to_hand_rect`), with that hand's
        mirroring; one crop per hand, all in one landmark call, no detector.

        Returns one `Hand` per previous hand, in order, whatever its presence: the caller
        decides when a track is lost (below `settings.presence_threshold`, MediaPipe's rule).
        """
        _check_side(side)
        if not previous:
            return []
        image = _as_array(image)
        rects = [_upright_rect(h.keypoints, h.rect) for h in previous]
        crops = self._landmarks(image, rects, [h.mirrored for h in previous])
        return [
            self._hand(c, side, 1, h.detection_box, h.detection_score)
            for c, h in zip(crops, previous, strict=True)
        ]

    # -- shared ---------------------------------------------------------------------------
    def _landmarks(
        self, image: np.ndarray, rects: Sequence[RotatedRect], mirrored: Sequence[bool]
    ) -> list[_Crop]:
        """One batched landmark call over the crops of `rects` -> outputs in image pixels."""
        size = LANDMARK_INPUT_SIZE
        matrices = np.stack(
            [rect_to_crop_matrix(r, size, f) for r, f in zip(rects, mirrored, strict=True)]
        )
        batch = np.empty((len(rects), size, size, *image.shape[2:]), image.dtype)
        for i, (m, crop) in enumerate(zip(matrices, batch, strict=True)):
            # A rect's mirrored crop is its plain crop flipped (the second pass asks for both;
            # tested equal to warping the mirrored matrix): no second warp.
            twin = next(
                (j for j in range(i) if rects[j] == rects[i] and mirrored[j] != mirrored[i]), None
            )
            if twin is None:
                warp_crop(image, m, size, out=crop)
            else:
                _flip_into(batch[twin], crop)
        out = self.landmark_model(batch)
        # Every crop's outputs to the image at once (one batched inverse, not one per crop).
        lm = landmarks_to_image(
            np.asarray(out["landmarks"], dtype=np.float64).reshape(len(rects), -1, 3), matrices
        )
        world = world_landmarks_to_image(
            np.asarray(out["world_landmarks"], dtype=np.float64).reshape(len(rects), -1, 3),
            matrices,
        )
        presence = np.asarray(out["presence"], dtype=np.float64).reshape(-1)
        right = right_hand_score(np.asarray(out["handedness"]).reshape(-1), list(mirrored))
        return [
            _Crop(
                rects[i],
                bool(mirrored[i]),
                lm[i],
                world[i],
                float(presence[i]),
                float(right[i]),
            )
            for i in range(len(rects))
        ]

    @staticmethod
    def _hand(
        crop: _Crop,
        side: str | None,
        crops: int,
        box=None,
        score: float | None = None,
        readings: Sequence[_Crop] = (),
    ) -> Hand:
        readings = list(readings) or [crop]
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
            detection_score=None if score is None else float(score),
            crops=crops,
            crop_landmarks=np.stack([c.landmarks for c in readings]),
            crop_world=np.stack([c.world for c in readings]),
            crop_presence=np.array([c.presence for c in readings]),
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


def _flip_into(image: np.ndarray, out: np.ndarray) -> None:
    """`out[...] = image[:, ::-1]` for (H, W, C) uint8 crops, by OpenCV (30x numpy's copy
    through a negative stride); `out` is a contiguous item of a batch."""
    import cv2

    flipped = cv2.flip(image, 1, dst=out)
    if not np.shares_memory(flipped, out):  # OpenCV could not write into it
        out[...] = flipped


def detector_views(
    width: int, height: int, mirror: bool = False, tiles: int = 1
) -> list[np.ndarray]:
    """Image -> detector input affines (2, 3): the letterboxed photo, its mirror, and tiles.

    Tiles are squares of side 1.5 / tiles x the longer side, spread evenly over the
    letterboxed square (so neighbours overlap by half a tile for tiles = 2), black outside.
    """
    size = PALM_INPUT_SIZE
    full = letterbox_matrix(width, height, size)
    views = [full]
    if mirror:
        views.append(np.array([[-1.0, 0.0, size], [0.0, 1.0, 0.0]]) @ np.vstack([full, [0, 0, 1]]))
    if tiles > 1:
        long_side = float(max(width, height))
        side = min(1.5 / tiles, 1.0) * long_side
        origin = np.array([width, height]) / 2.0 - long_side / 2.0
        for row in range(tiles):
            for col in range(tiles):
                corner = origin + np.array([col, row]) * (long_side - side) / (tiles - 1)
                k = size / side
                views.append(np.array([[k, 0.0, -k * corner[0]], [0.0, k, -k * corner[1]]]))
    return views


def _as_array(image: ImageLike) -> np.ndarray:
    """The photo as a C-contiguous (H, W, 3) uint8 array (crops read it in place)."""
    return np.ascontiguousarray(np.asarray(image))


def _check_side(side: str | None) -> None:
    if side not in (None, "right", "left"):
        raise ValueError(f"side must be 'right', 'left' or None, not {side!r}")


def _next_rect(crop: _Crop) -> RotatedRect:
    """The upright rect from a crop's landmarks, or the crop's own rect when degenerate."""
    return _upright_rect(crop.landmarks[:, :2], crop.rect)


def _upright_rect(keypoints: np.ndarray, fallback: RotatedRect) -> RotatedRect:
    """The upright hand rect of keypoints (21, 2), or `fallback` when it is degenerate.

    A crop without a hand can put its landmarks on one spot (a zero-size rect).
    """
    rect = landmarks_to_hand_rect(keypoints)
    values = (rect.cx, rect.cy, rect.width, rect.height, rect.rotation)
    if not all(map(math.isfinite, values)) or min(rect.width, rect.height) < MIN_RECT_SIDE:
        return fallback
    return rect


def keypoints_in_crop(hand: Hand, size: int = LANDMARK_INPUT_SIZE) -> np.ndarray:
    """A hand's keypoints (21, 2) in the pixels of its final crop (for drawing, debugging)."""
    return apply_affine(rect_to_crop_matrix(hand.rect, size, hand.mirrored), hand.keypoints)
