"""Letterbox and palm-detector decoding against hand-computed cases."""

import numpy as np
import pytest

from handtex.camera import apply_affine, invert_affine
from handtex.frontend.anchors import PALM_NUM_ANCHORS, ssd_anchors
from handtex.frontend.palm import (
    BOX_SCALE,
    PalmDetections,
    decode_palm_detections,
    letterbox,
    letterbox_matrix,
    sigmoid_scores,
)


def test_letterbox_matrix_wide_image():
    m = letterbox_matrix(400, 200, 192)
    # k = 192 / 400 = 0.48; the 96-pixel-high picture is centred: 48 pixels above and below.
    np.testing.assert_allclose(m, [[0.48, 0, 0], [0, 0.48, 48]])
    np.testing.assert_allclose(apply_affine(m, np.array([[400.0, 200.0]])), [[192, 144]])


def test_letterbox_matrix_tall_image():
    m = letterbox_matrix(100, 300, 192)
    np.testing.assert_allclose(m, [[0.64, 0, 64], [0, 0.64, 0]])


def test_letterbox_pads_black_and_keeps_content():
    image = np.full((200, 400, 3), 200, np.uint8)
    tensor, m = letterbox(image)
    assert tensor.shape == (192, 192, 3) and tensor.dtype == np.uint8
    assert tensor[:47].max() == 0 and tensor[146:].max() == 0  # padding (bilinear edge aside)
    assert (tensor[50:142] == 200).all()
    np.testing.assert_allclose(m, letterbox_matrix(400, 200))


def test_sigmoid_scores_clip():
    np.testing.assert_allclose(
        sigmoid_scores([0.0, 1000.0, -1000.0]), [0.5, 1 / (1 + np.exp(-100)), 1 / (1 + np.exp(100))]
    )


def _raw(index, row, logit):
    boxes = np.zeros((2016, 18), np.float32)
    logits = np.full(2016, -10.0, np.float32)
    boxes[index] = row
    logits[index] = logit
    return boxes, logits


def test_decode_one_anchor():
    anchors = ssd_anchors()
    row = np.zeros(18)
    row[:4] = [19.2, -9.6, 38.4, 57.6]  # dx, dy, w, h in input pixels
    row[4:6] = [-19.2, 38.4]  # keypoint 0
    row[16:18] = [0.0, 0.0]  # keypoint 6 at the anchor centre
    det = decode_palm_detections(*_raw(2, row, 0.0), anchors)
    assert len(det) == 1
    cx, cy = 1.5 / 24, 0.5 / 24  # anchor 2
    cx, cy = cx + 0.1, cy - 0.05
    np.testing.assert_allclose(det.boxes[0], [cx - 0.1, cy - 0.15, cx + 0.1, cy + 0.15], atol=1e-7)
    np.testing.assert_allclose(det.keypoints[0, 0], [1.5 / 24 - 0.1, 0.5 / 24 + 0.2], atol=1e-7)
    np.testing.assert_allclose(det.keypoints[0, 6], [1.5 / 24, 0.5 / 24], atol=1e-7)
    assert det.scores[0] == pytest.approx(0.5)  # kept: the threshold is inclusive


def test_decode_drops_low_scores_and_negative_sizes():
    anchors = ssd_anchors()
    row = np.zeros(18)
    row[2:4] = [10.0, 10.0]
    assert len(decode_palm_detections(*_raw(5, row, -0.01), anchors)) == 0
    row[2] = -1.0
    assert len(decode_palm_detections(*_raw(5, row, 5.0), anchors)) == 0
    det = decode_palm_detections(*_raw(5, np.r_[0, 0, 10.0, 10.0, np.zeros(14)], 5.0), anchors)
    assert len(det) == 1 and det.scores[0] == pytest.approx(1 / (1 + np.exp(-5.0)))


@pytest.mark.parametrize("min_score", [0.5, 0.1, 0.0, 1.0])
def test_decoding_only_the_scoring_anchors_is_decoding_all_then_filtering(min_score):
    # Logits crowd the threshold's: the shortcut must keep exactly the anchors that score.
    rng = np.random.default_rng(int(min_score * 10))
    anchors = ssd_anchors()
    threshold = np.log(min_score / (1 - min_score)) if 0 < min_score < 1 else 0.0
    logits = (threshold + rng.normal(scale=1e-3, size=PALM_NUM_ANCHORS)).astype(np.float32)
    logits[:5] = [np.nan, 150.0, -150.0, threshold, threshold]
    raw = rng.normal(scale=40.0, size=(PALM_NUM_ANCHORS, 18)).astype(np.float32)
    got = decode_palm_detections(raw, logits, anchors, min_score=min_score)
    # all anchors decoded, then filtered (what the decoder did before the shortcut)
    scores = sigmoid_scores(logits.astype(np.float64))
    r, a = raw.astype(np.float64), anchors[:, None, :]
    centre = r[:, None, 0:2] / BOX_SCALE * a[..., 2:] + a[..., :2]
    size = r[:, None, 2:4] / BOX_SCALE * a[..., 2:]
    keep = np.flatnonzero((scores >= min_score) & (size[:, 0] >= 0).all(-1))
    assert len(got) == len(keep) > 0
    np.testing.assert_array_equal(got.scores, scores[keep])
    np.testing.assert_array_equal(got.boxes[:, :2], (centre - size / 2)[keep, 0])
    kp = r[:, 4:].reshape(-1, 7, 2) / BOX_SCALE * a[..., 2:] + a[..., :2]
    np.testing.assert_array_equal(got.keypoints, kp[keep])


def test_detections_to_image_pixels():
    det = PalmDetections(
        np.array([[48.0, 48.0, 96.0, 96.0]]), np.full((1, 7, 2), 96.0), np.array([0.9])
    )
    back = det.transformed(invert_affine(letterbox_matrix(400, 200)))
    # input 48 -> image 48 / 0.48 = 100 in x; (48 - 48) / 0.48 = 0 in y
    np.testing.assert_allclose(back.boxes, [[100, 0, 200, 100]])
    np.testing.assert_allclose(back.keypoints[0, 0], [200, 100])
