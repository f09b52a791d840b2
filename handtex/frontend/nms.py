"""Weighted non-maximum suppression (MediaPipe's WEIGHTED algorithm), numpy.

Rule (mediapipe/calculators/util/non_max_suppression_calculator.cc, v0.10.21): take the
best-scoring remaining detection; its cluster is every remaining detection (itself
included) whose IoU with it is above `min_suppression_threshold`; the cluster becomes one
detection whose box corners and keypoints are the score-weighted means over the cluster and
whose score is the best one's; repeat on the detections outside the cluster. The palm
detector's options (palm_detection_cpu.pbtxt): min_suppression_threshold 0.3,
overlap_type INTERSECTION_OVER_UNION, algorithm WEIGHTED.

Touching hands: two palms side by side or clasped can overlap by more than that IoU, and
MediaPipe's rule then averages them into one box between the two. With `same_palm_distance`
a detection joins a cluster only if it is also the same palm by its keypoints: its wrist and
middle-finger MCP within that share of the best box's longer side of the best one's (the
palm's own landmarks, as OKS-based NMS in pose estimation uses a person's keypoints). The
same palm seen in several detector views (whole photo, tiles) agrees on them to a few
percent; two hands have their wrists a palm apart. Only palms confident enough to stand on
their own (both scores >= MediaPipe's MIN_SCORE, 0.5) are kept apart so: a weak candidate's
keypoints are noise, and left unmerged it would take a landmark crop from another hand.
Tested on a constructed pair in tests/test_frontend_nms.py.
"""

from __future__ import annotations

import numpy as np

from handtex.frontend.palm import MIN_SCORE, PalmDetections

NMS_IOU_THRESHOLD = 0.3
# Half a palm: the same palm across views agrees far better, two palms differ by about one.
SAME_PALM_DISTANCE = 0.5
# The palm keypoints that say where a palm is and which way it points (palm.py's names).
_PALM_WRIST, _PALM_MIDDLE_MCP = 0, 2


def box_iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one box (4,) with boxes (N, 4), all [x1, y1, x2, y2]; 0 where the union is 0."""
    lo = np.maximum(box[:2], boxes[:, :2])
    hi = np.minimum(box[2:], boxes[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=-1)
    area = np.prod(box[2:] - box[:2])
    areas = np.prod(boxes[:, 2:] - boxes[:, :2], axis=-1)
    union = area + areas - inter
    return np.where(union > 0.0, inter / np.where(union > 0.0, union, 1.0), 0.0)


def palm_keypoint_distance(
    box: np.ndarray, keypoints: np.ndarray, others: np.ndarray
) -> np.ndarray:
    """How far other palms' wrist and middle MCP are from one palm's, in its box's longer side.

    Args:
        box: (4,) the palm's box; keypoints: (K, 2) its keypoints; others: (N, K, 2).
    Returns:
        (N,) the larger of the two keypoint distances, divided by the box's longer side
        (inf for a degenerate box: it matches nothing).
    """
    side = float(np.max(box[2:] - box[:2]))
    ids = [_PALM_WRIST, _PALM_MIDDLE_MCP]
    dist = np.linalg.norm(others[:, ids] - keypoints[None, ids], axis=-1).max(-1)
    return dist / side if side > 0.0 else np.full(len(others), np.inf)


def same_palm(
    detection: PalmDetections,
    others: PalmDetections,
    iou_threshold: float = NMS_IOU_THRESHOLD,
    same_palm_distance: float | None = SAME_PALM_DISTANCE,
) -> np.ndarray:
    """(N,) bool: which of `others` are the palm of `detection` (one detection): box IoU
    above `iou_threshold` and, unless `same_palm_distance` is None or one of the two scores
    is under MIN_SCORE, keypoints that agree (the module docstring)."""
    box = detection.boxes[0]
    match = box_iou(box, others.boxes) > iou_threshold
    if same_palm_distance is not None:
        near = palm_keypoint_distance(box, detection.keypoints[0], others.keypoints)
        weak = (others.scores < MIN_SCORE) | (detection.scores[0] < MIN_SCORE)
        match &= (near <= same_palm_distance) | weak
    return match


def weighted_nms(
    detections: PalmDetections,
    iou_threshold: float = NMS_IOU_THRESHOLD,
    max_detections: int | None = None,
    same_palm_distance: float | None = None,
) -> PalmDetections:
    """Merge overlapping detections into score-weighted means, best first.

    Args:
        detections: boxes (N, 4), keypoints (N, K, 2), scores (N,), any one frame.
        same_palm_distance: None for MediaPipe's rule (IoU alone); else a detection must
            also be the same palm by its keypoints (`same_palm`, the module docstring).
    Returns:
        At most `max_detections` merged detections (all when None), by decreasing score.
        A degenerate (zero-area) best box forms a cluster of its own rather than ending the
        loop as MediaPipe's does.
    """
    order = np.argsort(-detections.scores, kind="stable")
    remaining = detections.take(order)
    boxes, keypoints, scores = [], [], []
    while len(remaining) and (max_detections is None or len(scores) < max_detections):
        cluster = same_palm(remaining.take([0]), remaining, iou_threshold, same_palm_distance)
        cluster[0] = True
        w = remaining.scores[cluster]
        total = w.sum()
        boxes.append((remaining.boxes[cluster] * w[:, None]).sum(0) / total)
        keypoints.append((remaining.keypoints[cluster] * w[:, None, None]).sum(0) / total)
        scores.append(remaining.scores[0])
        remaining = remaining.take(np.flatnonzero(~cluster))
    k = detections.keypoints.shape[1:]
    return PalmDetections(
        np.array(boxes).reshape(-1, 4),
        np.array(keypoints).reshape((-1, *k)),
        np.array(scores, dtype=np.float64).reshape(-1),
    )
