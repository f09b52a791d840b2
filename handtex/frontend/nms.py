"""Weighted non-maximum suppression (MediaPipe's WEIGHTED algorithm), numpy.

Rule (mediapipe/calculators/util/non_max_suppression_calculator.cc, v0.10.21): take the
best-scoring remaining detection; its cluster is every remaining detection (itself
included) whose IoU with it is above `min_suppression_threshold`; the cluster becomes one
detection whose box corners and keypoints are the score-weighted means over the cluster and
whose score is the best one's; repeat on the detections outside the cluster. The palm
detector's options (palm_detection_cpu.pbtxt): min_suppression_threshold 0.3,
overlap_type INTERSECTION_OVER_UNION, algorithm WEIGHTED.
"""

from __future__ import annotations

import numpy as np

from handtex.frontend.palm import PalmDetections

NMS_IOU_THRESHOLD = 0.3


def box_iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one box (4,) with boxes (N, 4), all [x1, y1, x2, y2]; 0 where the union is 0."""
    lo = np.maximum(box[:2], boxes[:, :2])
    hi = np.minimum(box[2:], boxes[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=-1)
    area = np.prod(box[2:] - box[:2])
    areas = np.prod(boxes[:, 2:] - boxes[:, :2], axis=-1)
    union = area + areas - inter
    return np.where(union > 0.0, inter / np.where(union > 0.0, union, 1.0), 0.0)


def weighted_nms(
    detections: PalmDetections,
    iou_threshold: float = NMS_IOU_THRESHOLD,
    max_detections: int | None = None,
) -> PalmDetections:
    """Merge overlapping detections into score-weighted means, best first.

    Args:
        detections: boxes (N, 4), keypoints (N, K, 2), scores (N,), any one frame.
    Returns:
        At most `max_detections` merged detections (all when None), by decreasing score.
        A degenerate (zero-area) best box forms a cluster of its own rather than ending the
        loop as MediaPipe's does.
    """
    order = np.argsort(-detections.scores, kind="stable")
    remaining = detections.take(order)
    boxes, keypoints, scores = [], [], []
    while len(remaining) and (max_detections is None or len(scores) < max_detections):
        cluster = box_iou(remaining.boxes[0], remaining.boxes) > iou_threshold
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
