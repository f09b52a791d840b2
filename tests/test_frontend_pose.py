"""Hand regions from the body (handtex.frontend.pose): the pose decoding, MediaPipe
Holistic's ROI geometry (pose -> person rect, wrist/pinky/index -> re-crop rect, re-crop
points -> hand rect), and the front end's gate (`FrontEndSettings.pose`), with fake networks.

The fakes answer from the geometry the chain is meant to follow: the pose landmark fake
returns the person's points in the crop that rule gives, the re-crop fake the hand's
centre and side in its crop, and the landmark fake of tests/test_frontend_pipeline.py reads
the painted hand. A wrong rect, matrix or direction anywhere puts the hand off its crop.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_frontend_pipeline import HAND, FakeLandmarks, FakePalm, _palm_for, paint

from handtex.camera import apply_affine
from handtex.frontend.anchors import ssd_anchors
from handtex.frontend.palm import letterbox_matrix
from handtex.frontend.pipeline import FrontEndSettings, HandFrontEnd
from handtex.frontend.pose import (
    HAND_POINTS,
    HAND_RECROP_SIZE,
    POSE_ANCHOR_OPTIONS,
    POSE_DETECTOR_SIZE,
    POSE_LANDMARK_SIZE,
    POSE_NUM_ANCHORS,
    BodyHand,
    BodyPass,
    Person,
    PoseModels,
    alignment_rect,
    covered,
    decode_pose_detections,
    detection_to_pose_rect,
    pose_hand_rect,
    recrop_rect,
    recrop_to_hand_rect,
    visible_hands,
)
from handtex.frontend.roi import RotatedRect, landmarks_to_hand_rect, rect_to_crop_matrix

# -- geometry -------------------------------------------------------------------------------


def test_pose_anchors_are_mediapipes_2254():
    anchors = ssd_anchors(POSE_ANCHOR_OPTIONS)
    assert anchors.shape == (POSE_NUM_ANCHORS, 4)
    # 28 x 28 x 2 at stride 8, then 14 x 14 x 2, then 7 x 7 x 6 (three stride-32 layers)
    np.testing.assert_allclose(anchors[0], [0.5 / 28, 0.5 / 28, 1, 1])
    np.testing.assert_allclose(anchors[1568, :2], [0.5 / 14, 0.5 / 14])
    np.testing.assert_allclose(anchors[1568 + 392, :2], [0.5 / 7, 0.5 / 7])
    assert (anchors[1568 + 392 : 1568 + 392 + 6, :2] == anchors[1568 + 392, :2]).all()


def _raw_detection(anchor: np.ndarray, box: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    """The regressor row that decodes to `box` (4,) and `keypoints` (4, 2), normalised."""
    raw = np.zeros(12)
    raw[:2] = ((box[:2] + box[2:]) / 2 - anchor[:2]) * POSE_DETECTOR_SIZE
    raw[2:4] = (box[2:] - box[:2]) * POSE_DETECTOR_SIZE
    raw[4:] = ((keypoints - anchor[:2]) * POSE_DETECTOR_SIZE).ravel()
    return raw


def test_decode_pose_detection():
    anchors = ssd_anchors(POSE_ANCHOR_OPTIONS)
    regressors = np.zeros((POSE_NUM_ANCHORS, 12), np.float32)
    logits = np.full(POSE_NUM_ANCHORS, -10.0, np.float32)
    box = np.array([0.2, 0.1, 0.6, 0.9])
    kp = np.array([[0.4, 0.6], [0.4, 0.2], [0.4, 0.3], [0.4, 0.1]])
    regressors[2000] = _raw_detection(anchors[2000], box, kp)
    logits[2000] = 2.0
    logits[10] = -0.1  # just under 0.5: dropped
    det = decode_pose_detections(regressors, logits, anchors)
    assert len(det) == 1
    np.testing.assert_allclose(det.boxes[0], box, atol=1e-6)
    np.testing.assert_allclose(det.keypoints[0], kp, atol=1e-6)
    assert det.scores[0] == pytest.approx(1 / (1 + math.exp(-2.0)))


def test_alignment_and_person_rect():
    # hips at (100, 300), the full-body point straight above: upright, side 2 x 200 x 1.25
    rect = detection_to_pose_rect(np.array([[100, 300], [100, 100], [0, 0], [0, 0]], float))
    assert (rect.cx, rect.cy, rect.width, rect.height) == pytest.approx((100, 300, 500, 500))
    assert rect.rotation == pytest.approx(0.0)
    # the point to the right: the crop turns a quarter clockwise to put it up
    tilted = alignment_rect([0, 0], [50, 0])
    assert tilted.width == pytest.approx(100) and tilted.rotation == pytest.approx(math.pi / 2)


def test_pose_hand_rect_and_recrop_rect():
    wrist, index, pinky = [100.0, 200.0], [90.0, 100.0], [120.0, 100.0]
    points = np.array([wrist, pinky, index])
    # middle finger estimate (2 index + pinky) / 3 = (100, 100), 100 px above the wrist
    rect = pose_hand_rect(points)
    assert (rect.cx, rect.cy, rect.width, rect.height) == pytest.approx((100, 100, 200, 200))
    assert rect.rotation == pytest.approx(0.0)
    wide = recrop_rect(points)  # shifted 0.1 of its side up, then x 2.7
    assert (wide.cx, wide.cy, wide.width) == pytest.approx((100, 80, 540))
    # the same hand pointing left (fingers at smaller x): turned, the shift along its own up
    turned = recrop_rect(np.array([[300.0, 100.0], [200.0, 115.0], [200.0, 92.5]]))
    assert turned.rotation == pytest.approx(-math.pi / 2)
    assert (turned.cx, turned.cy) == pytest.approx((200 - 20, 100))


def test_recrop_points_to_hand_rect():
    # centre (50, 50), the point 30 px below it: upright (centre -> point points down)
    rect = recrop_to_hand_rect(np.array([[50.0, 50.0], [50.0, 80.0]]))
    assert (rect.cx, rect.cy, rect.width, rect.height) == pytest.approx((50, 44, 60, 60))
    assert rect.rotation == pytest.approx(0.0)
    # the point to the left of the centre: the hand's fingers point right
    rect = recrop_to_hand_rect(np.array([[50.0, 50.0], [20.0, 50.0]]))
    assert rect.rotation == pytest.approx(math.pi / 2)
    assert (rect.cx, rect.cy) == pytest.approx((56, 50))


def _person(points: dict[str, np.ndarray], visibility: dict[str, float]) -> Person:
    keypoints = np.zeros((39, 2))
    vis = np.zeros(39)
    for side, p in points.items():
        keypoints[list(HAND_POINTS[side])] = p
        vis[HAND_POINTS[side][0]] = visibility[side]
    return Person(RotatedRect(0, 0, 1, 1), 0.9, 0.9, keypoints, vis)


def test_visible_hands_and_covered():
    left = np.array([[100.0, 200.0], [120.0, 100.0], [90.0, 100.0]])
    right = left + [300.0, 0.0]
    person = _person({"left": left, "right": right}, {"left": 0.9, "right": 0.3})
    hands = visible_hands([person], 0.5)
    assert [(h.person, h.side) for h in hands] == [(0, "left")]
    assert len(visible_hands([person], 0.1)) == 2
    hand = hands[0]
    assert covered(hand, [np.array([80.0, 80.0, 130.0, 190.0])])  # holds the middle finger
    assert covered(hand, [np.array([105.0, 205.0, 150.0, 260.0])])  # the wrist, with margin
    assert not covered(hand, [np.array([300.0, 80.0, 400.0, 200.0])])
    assert not covered(hand, [])


# -- the chain with fakes -------------------------------------------------------------------

IMAGE_SIZE = (640, 480)
HIPS, HEAD = np.array([300.0, 460.0]), np.array([300.0, 160.0])  # full-body point: above


def pose_points() -> np.ndarray:
    """The painted right hand as the pose sees it (wrist, pinky, index, the person's left)."""
    return np.array([HAND[0], HAND[17], HAND[5]])


class FakePoseDetector:
    def __init__(self, score_logit: float = 3.0):
        m = letterbox_matrix(*IMAGE_SIZE, POSE_DETECTOR_SIZE)
        anchors = ssd_anchors(POSE_ANCHOR_OPTIONS)
        norm = lambda p: (np.asarray(p) @ m[:, :2].T + m[:, 2]) / POSE_DETECTOR_SIZE  # noqa: E731
        kp = norm([HIPS, HEAD, HEAD, HEAD])
        box = np.r_[norm([200, 100]), norm([400, 470])]
        self.raw = np.zeros((1, POSE_NUM_ANCHORS, 12), np.float32)
        self.raw[0, 2100] = _raw_detection(anchors[2100], box, kp)
        self.logits = np.full((1, POSE_NUM_ANCHORS), -20.0, np.float32)
        self.logits[0, 2100] = score_logit
        self.calls = 0

    def __call__(self, images):
        assert images.shape[1:] == (POSE_DETECTOR_SIZE, POSE_DETECTOR_SIZE, 3)
        self.calls += 1
        return self.raw, self.logits


class FakePoseLandmarks:
    """The person's hand points in the crop of the person rect the chain is meant to use."""

    def __init__(self, visibility_logit: float = 4.0, presence: float = 0.95):
        rect = detection_to_pose_rect(np.array([HIPS, HEAD, HEAD, HEAD]))
        m = rect_to_crop_matrix(rect, POSE_LANDMARK_SIZE)
        self.out = np.zeros((1, 39, 5), np.float32)
        self.out[0, :, 3] = -6.0  # the others invisible
        self.out[0, list(HAND_POINTS["left"]), :2] = apply_affine(m, pose_points())
        self.out[0, HAND_POINTS["left"][0], 3] = visibility_logit
        self.presence = presence
        self.images = 0

    def __call__(self, images):
        assert images.shape[1:] == (POSE_LANDMARK_SIZE, POSE_LANDMARK_SIZE, 3)
        self.images += len(images)
        n = len(images)
        return {
            "pose_landmarks": np.repeat(self.out, n, 0),
            "pose_presence": np.full(n, self.presence),
        }


class FakeRecrop:
    """The painted hand's centre and a point half its rect's side below it, in the crop of
    the re-crop rect the chain is meant to use."""

    def __init__(self):
        m = rect_to_crop_matrix(recrop_rect(pose_points()), HAND_RECROP_SIZE)
        hand = landmarks_to_hand_rect(HAND)  # upright: its rotation is ~0
        centre = hand.centre
        self.points = apply_affine(m, np.array([centre, centre + [0.0, hand.width / 2]]))
        self.images = 0

    def __call__(self, images):
        assert images.shape[1:] == (HAND_RECROP_SIZE, HAND_RECROP_SIZE, 3)
        self.images += len(images)
        return np.repeat(self.points[None], len(images), 0).astype(np.float32)


def no_palm() -> FakePalm:
    return FakePalm(IMAGE_SIZE, [], [], [], index=())


def front_end(settings: FrontEndSettings, palm=None, **pose):
    image, painted = paint(HAND)
    models = PoseModels(
        pose.get("detector") or FakePoseDetector(),
        pose.get("landmarks") or FakePoseLandmarks(),
        pose.get("recrop") or FakeRecrop(),
    )
    landmarks = FakeLandmarks()
    front = HandFrontEnd(palm or no_palm(), landmarks, settings, models)
    return front, image, painted, models, landmarks


def test_body_pass_reads_the_person_in_image_pixels():
    image, _ = paint(HAND)
    body = BodyPass(PoseModels(FakePoseDetector(), FakePoseLandmarks(), FakeRecrop()))
    (person,) = body.people(image, max_people=2)
    np.testing.assert_allclose(person.hand_points("left"), pose_points(), atol=1e-3)
    assert person.wrist_visibility("left") == pytest.approx(1 / (1 + math.exp(-4.0)))
    assert person.wrist_visibility("right") < 0.01
    # no person when the landmark network says so, none when the detector finds none
    body = BodyPass(PoseModels(FakePoseDetector(), FakePoseLandmarks(presence=0.3), FakeRecrop()))
    assert body.people(image, 2) == []
    body = BodyPass(PoseModels(FakePoseDetector(-3.0), FakePoseLandmarks(), FakeRecrop()))
    assert body.people(image, 2) == []


def test_hand_rect_from_the_recrop_points():
    image, _ = paint(HAND)
    body = BodyPass(PoseModels(FakePoseDetector(), FakePoseLandmarks(), FakeRecrop()))
    hand = BodyHand(0, "left", 0.9, pose_points(), recrop_rect(pose_points()))
    (rect,) = body.hand_rects(image, [hand])
    expected = landmarks_to_hand_rect(HAND)
    assert (rect.cx, rect.cy + 0.1 * rect.height) == pytest.approx((expected.cx, expected.cy))
    assert rect.width == pytest.approx(expected.width)


def test_auto_finds_the_hand_the_detector_missed():
    front, image, painted, models, _ = front_end(FrontEndSettings(tiling="never", pose="auto"))
    (hand,) = front.detect_hands(image)
    assert hand.detector_pass == "pose"
    np.testing.assert_allclose(hand.keypoints, painted, atol=1.0)
    assert models.detector.calls == 1 and models.recrop.images == 1


def test_never_and_no_pose_models_run_no_pose_network():
    front, image, _, models, _ = front_end(FrontEndSettings(tiling="never", pose="never"))
    assert front.detect_hands(image) == []
    assert models.detector.calls == 0
    plain = HandFrontEnd(no_palm(), FakeLandmarks(), FrontEndSettings(pose="always"))
    assert plain.body is None and not plain.pose_pass_runs(0, 8)
    assert plain.detect_hands(image) == []


def test_auto_skips_the_pose_when_enough_hands_are_found():
    box, kp = _palm_for(HAND)
    palm = FakePalm(IMAGE_SIZE, [box], [kp], [5.0])
    front, image, painted, models, _ = front_end(
        FrontEndSettings(tiling="never", pose="auto"), palm
    )
    (hand,) = front.detect_hands(image, wanted=1)
    assert hand.detector_pass == "photo" and models.detector.calls == 0


def test_always_runs_the_pose_but_crops_no_hand_already_found():
    box, kp = _palm_for(HAND)
    palm = FakePalm(IMAGE_SIZE, [box], [kp], [5.0])
    front, image, _, models, landmarks = front_end(
        FrontEndSettings(tiling="never", pose="always"), palm
    )
    (hand,) = front.detect_hands(image)
    assert hand.detector_pass == "photo"
    assert models.detector.calls == 1 and models.landmarks.images == 1
    assert models.recrop.images == 0 and sum(landmarks.batches) == 3  # the palm's 1 + 2 only


def test_an_invisible_wrist_gets_no_crop():
    front, image, _, models, landmarks = front_end(
        FrontEndSettings(tiling="never", pose="auto"),
        landmarks=FakePoseLandmarks(visibility_logit=-1.0),  # 0.27 < 0.5
    )
    assert front.detect_hands(image) == []
    assert models.detector.calls == 1 and models.recrop.images == 0 and landmarks.batches == []


def test_settings_check_the_pose_choice():
    with pytest.raises(ValueError, match="pose"):
        FrontEndSettings(pose="sometimes")
    with pytest.raises(ValueError, match="pose_max_people"):
        FrontEndSettings(pose_max_people=0)
    assert FrontEndSettings().pose == "never"


def test_a_recrop_that_points_nowhere_gives_no_crop():
    class Nowhere(FakeRecrop):
        def __call__(self, images):
            self.images += len(images)
            return np.full((len(images), 2, 2), 128.0, np.float32)  # both points on one spot

    front, image, _, models, landmarks = front_end(
        FrontEndSettings(tiling="never", pose="auto"), recrop=Nowhere()
    )
    assert front.detect_hands(image) == []
    assert models.recrop.images == 1 and landmarks.batches == []


def test_runtime_setting_and_loader(monkeypatch, tmp_path):
    from handtex.runtime.models import load_pose_models
    from handtex.runtime.settings import RuntimeSettings

    assert RuntimeSettings().detector_pose == "never"
    monkeypatch.setenv("HANDTEX_DETECTOR_POSE", "auto")
    assert RuntimeSettings().detector_pose == "auto"
    assert load_pose_models(tmp_path) is None  # no body networks there: no pose pass
    pytest.importorskip("onnxruntime")
    models = load_pose_models(Path(__file__).resolve().parents[1] / "models" / "mediapipe", 1)
    regressors, logits = models.detector(np.zeros((1, 224, 224, 3), np.uint8))
    assert regressors.shape == (1, POSE_NUM_ANCHORS, 12) and logits.shape == (1, POSE_NUM_ANCHORS)
    out = models.landmarks(np.zeros((2, 256, 256, 3), np.uint8))
    assert out["pose_landmarks"].shape == (2, 39, 5) and out["pose_presence"].shape == (2,)
    assert models.recrop(np.zeros((1, 256, 256, 3), np.uint8)).shape == (1, 2, 2)


def test_a_given_box_runs_no_pose_network():
    front, image, painted, models, _ = front_end(FrontEndSettings(tiling="never", pose="always"))
    hand = front.landmarks_in_box(image, np.r_[HAND.min(0), HAND.max(0)])
    np.testing.assert_allclose(hand.keypoints, painted, atol=1.0)
    assert models.detector.calls == 0 and models.landmarks.images == 0
