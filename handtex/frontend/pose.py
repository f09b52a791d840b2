"""Hand regions from the body, as MediaPipe Holistic finds them: pose -> wrist -> hand rect.

The palm detector misses hands it sees too small (a full-body photo) or half hidden; the
person they belong to is often plain to see. Holistic's chain, in image pixels:

1. the pose detector (`pose_detection`, 224 x 224 letterboxed photo, 2254 SSD anchors) finds
   people: a box and 4 keypoints each (hip centre, a point on the full-body circle, shoulder
   centre, a point on the upper-body circle), weighted NMS at IoU 0.3;
2. each person's rect (`detection_to_pose_rect`): centred on the hips, side twice the
   distance to the full-body point, turned so that hips -> that point points up, x 1.25
   (PoseDetectionToRoi);
3. the pose landmark network (`pose_landmark_full`, 256 x 256 crop of the rect) gives 33
   keypoints with a visibility each; a person counts when its presence is > 0.5;
4. each hand whose wrist is visible (MediaPipe: visibility > 0.1) gets the rect of its wrist,
   pinky and index keypoints (`pose_hand_rect`: HandDetectionsFromPoseToRectsCalculator),
   widened for the re-crop network (x 2.7, shifted -0.1 up, `recrop_rect`;
   HandLandmarksFromPoseToRecropRoi);
5. the re-crop network (`hand_recrop`, 256 x 256) points at the hand: centre and a point half
   the hand rect's side from it (`recrop_to_hand_rect`: turned so centre -> point points
   down, shifted -0.1 up; HandRecropByRoiCpu); that rect is the landmark network's crop.

Options are MediaPipe v0.10.21's graph configs as compiled into the wheel's framework
bindings (models/mediapipe/README.md). "Left" and "right" here are the person's own
(BlazePose's naming), as `Person.hand_points` takes them.

`body_hands` is the front end's extra pass (`HandFrontEnd.detect_hands`, setting
`FrontEndSettings.pose`): it runs only when the detector passes found fewer hands than
wanted, and crops only the visible pose hands no found hand already covers; the landmark
network's two passes and presence then decide, as for a palm.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from handtex.camera import apply_affine, invert_affine, warp_crop
from handtex.frontend.anchors import SsdAnchorOptions, ssd_anchors
from handtex.frontend.nms import weighted_nms
from handtex.frontend.palm import (
    PalmDetections,
    decode_palm_detections,
    letterbox_matrix,
    sigmoid_scores,
)
from handtex.frontend.roi import RotatedRect, rect_to_crop_matrix, transform_rect, upright_rotation

log = logging.getLogger(__name__)

POSE_DETECTOR_SIZE = 224
POSE_LANDMARK_SIZE = 256
HAND_RECROP_SIZE = 256
# PoseDetectionCpu's SsdAnchorsCalculator and TensorsToDetectionsCalculator options.
POSE_ANCHOR_OPTIONS = SsdAnchorOptions(
    input_size_width=224,
    input_size_height=224,
    min_scale=0.1484375,
    max_scale=0.75,
    strides=(8, 16, 32, 32, 32),
    aspect_ratios=(1.0,),
    anchor_offset_x=0.5,
    anchor_offset_y=0.5,
    fixed_anchor_size=True,
)
POSE_NUM_ANCHORS = 2254  # 28*28*2 + 14*14*2 + 7*7*6
POSE_NUM_KEYPOINTS = 4
POSE_BOX_SCALE = 224.0
POSE_MIN_SCORE = 0.5
POSE_NMS_IOU = 0.3
POSE_PRESENCE = 0.5  # TensorsToPoseLandmarksAndSegmentation's ThresholdingCalculator
HIP_CENTRE, FULL_BODY = 0, 1  # the detection keypoints PoseDetectionToRoi aligns
POSE_RECT_SCALE = 1.25
# BlazePose's 33 keypoints: (wrist, pinky, index) of each hand, the person's own side.
HAND_POINTS = {"left": (15, 17, 19), "right": (16, 18, 20)}
WRIST_VISIBILITY = 0.1  # HandVisibilityFromHandLandmarksFromPose's threshold
RECROP_SCALE = 2.7
RECROP_SHIFT_Y = -0.1
RECROP_TARGET = -math.pi / 2.0  # HandRecropByRoiCpu: rotation_vector_target_angle -90
RECROP_HAND_SHIFT_Y = -0.1

DetectorModel = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
LandmarkModel = Callable[[np.ndarray], dict[str, np.ndarray]]
RecropModel = Callable[[np.ndarray], np.ndarray]


@dataclass
class PoseModels:
    """The three body networks as callables (onnxruntime sessions in the service and the
    benchmark, fakes in tests):

    - `detector(images)`: uint8 (B, 224, 224, 3) -> (pose_regressors (B, 2254, 12),
      pose_logits (B, 2254));
    - `landmarks(images)`: uint8 (B, 256, 256, 3) -> dict with `pose_landmarks` (B, 39, 5)
      and `pose_presence` (B,);
    - `recrop(images)`: uint8 (B, 256, 256, 3) -> (B, 2, 2) input pixels.
    """

    detector: DetectorModel
    landmarks: LandmarkModel
    recrop: RecropModel


@dataclass
class Person:
    """One person the pose networks read, image pixels.

    rect: the pose landmark network's crop; score: the detection's; presence: the landmark
    network's; keypoints (39, 2); visibility (39,) probabilities.
    """

    rect: RotatedRect
    score: float
    presence: float
    keypoints: np.ndarray
    visibility: np.ndarray

    def hand_points(self, side: str) -> np.ndarray:
        """(3, 2) wrist, pinky, index of the person's `side` ("left" or "right") hand."""
        return self.keypoints[list(HAND_POINTS[side])]

    def wrist_visibility(self, side: str) -> float:
        return float(self.visibility[HAND_POINTS[side][0]])


@dataclass(frozen=True)
class BodyHand:
    """A hand the pose says is there: whose, which side (the person's), how visible its
    wrist is, and the rect the re-crop network is given."""

    person: int
    side: str
    visibility: float
    points: np.ndarray  # (3, 2) wrist, pinky, index
    recrop: RotatedRect


def decode_pose_detections(
    regressors: np.ndarray,
    logits: np.ndarray,
    anchors: np.ndarray,
    min_score: float = POSE_MIN_SCORE,
) -> PalmDetections:
    """One image's raw pose detector outputs -> detections in the normalised input frame
    (boxes (N, 4), keypoints (N, 4, 2), scores), in anchor order: the palm decoder
    (`handtex.frontend.palm.decode_palm_detections`) with the pose detector's anchors, box
    scale (224-px units) and 4 keypoints."""
    return decode_palm_detections(
        regressors, logits, anchors, min_score, POSE_BOX_SCALE, POSE_NUM_KEYPOINTS
    )


def alignment_rect(start, end, target: float = math.pi / 2.0) -> RotatedRect:
    """AlignmentPointsRectsCalculator: a square centred on `start`, side twice the distance
    to `end`, turned so that start -> end points at `target` (90 degrees: up)."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    side = 2.0 * float(np.linalg.norm(end - start))
    return RotatedRect(
        float(start[0]), float(start[1]), side, side, upright_rotation(start, end, target)
    )


def detection_to_pose_rect(keypoints: np.ndarray) -> RotatedRect:
    """A pose detection's keypoints (4, 2), image pixels -> the pose landmark crop."""
    rect = alignment_rect(keypoints[HIP_CENTRE], keypoints[FULL_BODY])
    return transform_rect(rect, POSE_RECT_SCALE, POSE_RECT_SCALE, square_long=True)


def pose_hand_rect(points: np.ndarray) -> RotatedRect:
    """HandDetectionsFromPoseToRectsCalculator: the pose's wrist, pinky, index (3, 2) ->
    a square centred on the middle finger estimate (2 index + pinky) / 3, side twice its
    distance from the wrist, turned so that wrist -> middle points up."""
    wrist, pinky, index = np.asarray(points, float)
    middle = (2.0 * index + pinky) / 3.0
    side = 2.0 * float(np.linalg.norm(middle - wrist))
    rotation = upright_rotation(wrist, middle)
    return RotatedRect(float(middle[0]), float(middle[1]), side, side, rotation)


def recrop_rect(points: np.ndarray) -> RotatedRect:
    """The re-crop network's input rect: `pose_hand_rect` x 2.7, shifted -0.1 up, square."""
    return transform_rect(
        pose_hand_rect(points), RECROP_SCALE, RECROP_SCALE, shift_y=RECROP_SHIFT_Y, square_long=True
    )


def recrop_to_hand_rect(points: np.ndarray) -> RotatedRect:
    """The re-crop network's 2 points (2, 2), image pixels -> the landmark network's rect."""
    rect = alignment_rect(points[0], points[1], RECROP_TARGET)
    return transform_rect(rect, shift_y=RECROP_HAND_SHIFT_Y, square_long=True)


def _to_image(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Input pixels (..., 2) of a crop made by `matrix` (image -> crop) -> image pixels."""
    return apply_affine(invert_affine(matrix), np.asarray(points, np.float64))


def _crops(image: np.ndarray, matrices: Sequence[np.ndarray], size: int) -> np.ndarray:
    batch = np.empty((len(matrices), size, size, *image.shape[2:]), image.dtype)
    for m, out in zip(matrices, batch, strict=True):
        warp_crop(image, m, size, out=out)
    return batch


class BodyPass:
    """The pose networks' part of Holistic's chain over `PoseModels` (the module docstring)."""

    def __init__(self, models: PoseModels) -> None:
        self.models = models
        self.anchors = ssd_anchors(POSE_ANCHOR_OPTIONS)
        if len(self.anchors) != POSE_NUM_ANCHORS:  # the options above are the contract
            raise AssertionError(f"{len(self.anchors)} pose anchors, expected {POSE_NUM_ANCHORS}")

    def detect_people(self, image: np.ndarray, max_people: int) -> list[PalmDetections]:
        """Pose detections in image pixels, best first (at most `max_people`): one call."""
        size = POSE_DETECTOR_SIZE
        view = letterbox_matrix(image.shape[1], image.shape[0], size)
        regressors, logits = self.models.detector(_crops(image, [view], size))
        det = decode_pose_detections(np.asarray(regressors)[0], np.asarray(logits)[0], self.anchors)
        to_image = invert_affine(view)
        to_image[:, :2] *= size
        det = weighted_nms(det.transformed(to_image), POSE_NMS_IOU, same_palm_distance=None)
        return det.take(np.arange(min(len(det), max_people)))

    def people(self, image: np.ndarray, max_people: int) -> list[Person]:
        """The people present (pose presence > 0.5), each read by the pose landmark network:
        one detector call, then one landmark call over all of them."""
        det = self.detect_people(image, max_people)
        if not len(det):
            return []
        rects = [detection_to_pose_rect(k) for k in det.keypoints]
        size = POSE_LANDMARK_SIZE
        matrices = [rect_to_crop_matrix(r, size) for r in rects]
        out = self.models.landmarks(_crops(image, matrices, size))
        raw = np.asarray(out["pose_landmarks"], np.float64).reshape(len(rects), -1, 5)
        presence = np.asarray(out["pose_presence"], np.float64).reshape(-1)
        people = []
        for i, (rect, m) in enumerate(zip(rects, matrices, strict=True)):
            if presence[i] <= POSE_PRESENCE:
                continue
            people.append(
                Person(
                    rect,
                    float(det.scores[i]),
                    float(presence[i]),
                    _to_image(raw[i, :, :2], m),
                    sigmoid_scores(raw[i, :, 3]),
                )
            )
        return people

    def hand_rects(self, image: np.ndarray, hands: Sequence[BodyHand]) -> list[RotatedRect]:
        """The landmark network's rect of each pose hand: one re-crop call over all."""
        if not hands:
            return []
        size = HAND_RECROP_SIZE
        matrices = [rect_to_crop_matrix(h.recrop, size) for h in hands]
        points = np.asarray(self.models.recrop(_crops(image, matrices, size)), np.float64)
        points = points.reshape(len(hands), 2, 2)
        return [recrop_to_hand_rect(_to_image(p, m)) for p, m in zip(points, matrices, strict=True)]


def visible_hands(people: Sequence[Person], min_visibility: float) -> list[BodyHand]:
    """Every hand of `people` whose wrist is visible above `min_visibility`, person by person
    (left, then right)."""
    hands = []
    for i, person in enumerate(people):
        for side in ("left", "right"):
            visibility = person.wrist_visibility(side)
            if visibility > min_visibility:
                points = person.hand_points(side)
                hands.append(BodyHand(i, side, visibility, points, recrop_rect(points)))
    return hands


def covered(hand: BodyHand, boxes: Sequence[np.ndarray], margin: float = 0.25) -> bool:
    """Whether a found hand's keypoint box (x1, y1, x2, y2), grown by `margin` of its longer
    side on each side, holds this pose hand's wrist or its middle-finger estimate: that
    hand is found already and needs no crop."""
    wrist, pinky, index = hand.points
    probes = np.stack([wrist, (2.0 * index + pinky) / 3.0])
    for box in boxes:
        box = np.asarray(box, float)
        grow = margin * float(np.max(box[2:] - box[:2]))
        lo, hi = box[:2] - grow, box[2:] + grow
        if np.any(np.all((probes >= lo) & (probes <= hi), axis=1)):
            return True
    return False
