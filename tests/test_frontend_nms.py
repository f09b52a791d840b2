"""Weighted NMS against hand-computed clusters."""

import numpy as np
import pytest

from handtex.frontend.nms import (
    NMS_IOU_THRESHOLD,
    SAME_PALM_DISTANCE,
    box_iou,
    palm_keypoint_distance,
    same_palm,
    weighted_nms,
)
from handtex.frontend.palm import PalmDetections


def test_box_iou():
    a = np.array([0.0, 0.0, 10.0, 10.0])
    boxes = np.array(
        [[0, 0, 10, 10], [1, 0, 11, 10], [5, 5, 15, 15], [20, 20, 30, 30], [3, 3, 3, 3]]
    )
    np.testing.assert_allclose(box_iou(a, boxes), [1.0, 90 / 110, 25 / 175, 0.0, 0.0])
    assert box_iou(np.zeros(4), np.zeros((1, 4)))[0] == 0.0  # empty union


def _dets():
    boxes = np.array([[1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 10]], float)
    keypoints = np.stack([np.full((7, 2), v) for v in (1.0, 5.0, 0.0)])
    return PalmDetections(boxes, keypoints, np.array([0.6, 0.8, 0.9]))


def test_weighted_nms_merges_the_cluster():
    out = weighted_nms(_dets(), iou_threshold=0.3)
    assert len(out) == 2
    # Cluster of the 0.9 box: itself and the 0.6 box (IoU 0.82): weights 0.9 and 0.6.
    np.testing.assert_allclose(out.boxes[0], [0.4, 0, 10.4, 10])
    np.testing.assert_allclose(out.keypoints[0], 0.4)
    np.testing.assert_allclose(out.scores, [0.9, 0.8])  # the best one's score, not the mean
    np.testing.assert_allclose(out.boxes[1], [20, 20, 30, 30])


def test_weighted_nms_threshold_is_strict():
    iou = 90 / 110
    assert len(weighted_nms(_dets(), iou_threshold=iou + 1e-9)) == 3
    assert len(weighted_nms(_dets(), iou_threshold=iou - 1e-9)) == 2


def test_weighted_nms_max_and_empty():
    assert len(weighted_nms(_dets(), max_detections=1)) == 1
    empty = weighted_nms(_dets().take(np.array([], int)))
    assert len(empty) == 0 and empty.keypoints.shape == (0, 7, 2)


def test_degenerate_best_box_is_its_own_cluster():
    dets = _dets()
    dets.boxes[2] = [5, 5, 5, 5]
    out = weighted_nms(dets)
    assert len(out) == 3 and out.scores[0] == pytest.approx(0.9)


def _palm(box, wrist, mcp):
    """One palm detection: its box, wrist (keypoint 0) and middle MCP (keypoint 2); the other
    palm keypoints at the box centre."""
    box = np.asarray(box, float)
    keypoints = np.tile((box[:2] + box[2:]) / 2, (7, 1))
    keypoints[0], keypoints[2] = wrist, mcp
    return box, keypoints


def _touching_hands():
    """A handshake: two palms on one another (box IoU 0.75, far above MediaPipe's 0.3),
    fingers pointing opposite ways, and hand A seen again by a tile (a few pixels off)."""
    a = _palm([0, 0, 100, 100], [0, 50], [100, 50])  # fingers to the right
    b = _palm([10, 5, 110, 105], [110, 55], [10, 55])  # fingers to the left
    a_tile = _palm([3, 2, 104, 101], [2, 52], [103, 49])
    boxes = np.stack([a[0], b[0], a_tile[0]])
    keypoints = np.stack([a[1], b[1], a_tile[1]])
    return PalmDetections(boxes, keypoints, np.array([0.9, 0.8, 0.7]))


def test_touching_hands_stay_two_where_iou_alone_merges_them():
    dets = _touching_hands()
    assert box_iou(dets.boxes[0], dets.boxes[1:2])[0] > 0.7
    mediapipe = weighted_nms(dets, NMS_IOU_THRESHOLD)
    assert len(mediapipe) == 1  # one box between the two hands: hand B is lost
    ours = weighted_nms(dets, NMS_IOU_THRESHOLD, same_palm_distance=SAME_PALM_DISTANCE)
    assert len(ours) == 2
    # Hand A merged with its tile twin (weights 0.9 and 0.7), hand B untouched.
    np.testing.assert_allclose(ours.boxes[0], (0.9 * dets.boxes[0] + 0.7 * dets.boxes[2]) / 1.6)
    np.testing.assert_allclose(ours.boxes[1], dets.boxes[1])
    np.testing.assert_allclose(ours.keypoints[1, [0, 2]], [[110, 55], [10, 55]])


def test_same_palm_and_keypoint_distance():
    dets = _touching_hands()
    a = dets.take([0])
    np.testing.assert_array_equal(same_palm(a, dets), [True, False, True])
    np.testing.assert_array_equal(same_palm(a, dets, same_palm_distance=None), [True] * 3)
    dist = palm_keypoint_distance(dets.boxes[0], dets.keypoints[0], dets.keypoints)
    np.testing.assert_allclose(dist, [0.0, np.hypot(110, 5) / 100, np.hypot(3, 1) / 100])
    # A weak candidate (under MediaPipe's 0.5) over hand A is that palm whatever its
    # keypoints say: they are noise, and it must not cost another hand its crop.
    weak = dets.take([1])
    weak.scores[:] = 0.3
    assert same_palm(a, weak)[0] and same_palm(weak, dets.take([0]))[0]
    # A degenerate box matches nothing (not even itself by keypoints).
    assert np.isinf(palm_keypoint_distance(np.zeros(4), dets.keypoints[0], dets.keypoints)).all()
