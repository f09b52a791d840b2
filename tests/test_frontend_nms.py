"""Weighted NMS against hand-computed clusters."""

import numpy as np
import pytest

from handtex.frontend.nms import box_iou, weighted_nms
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
