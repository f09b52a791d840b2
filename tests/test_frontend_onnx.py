"""HandFrontEnd on the committed MediaPipe ONNX graphs (skips without onnxruntime or them).

No photo is needed: a blank image has no hand, and the contract (shapes, names, batching of
several crops into one call) is what this pins. The graphs' own accuracy is tested with
the graphs.
"""

from pathlib import Path

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")

from handtex.frontend.pipeline import FrontEndSettings, HandFrontEnd  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "models" / "mediapipe"
PALM, LANDMARK = MODELS / "palm_detection_full.onnx", MODELS / "hand_landmark_full.onnx"
pytestmark = pytest.mark.skipif(
    not (PALM.exists() and LANDMARK.exists()), reason="MediaPipe ONNX graphs not built"
)


def _session(path):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module")
def front():
    palm, landmark = _session(PALM), _session(LANDMARK)
    names = [o.name for o in landmark.get_outputs()]

    def palm_model(images):
        return tuple(palm.run(["box_regressors", "score_logits"], {"image": images}))

    def landmark_model(images):
        return dict(zip(names, landmark.run(names, {"image": images}), strict=True))

    return HandFrontEnd(palm_model, landmark_model, FrontEndSettings())


def test_blank_photo_has_no_hand(front):
    image = np.full((480, 640, 3), 127, np.uint8)
    assert front.detect_hands(image) == []
    hand = front.landmarks_in_box(image, [200, 150, 400, 350])
    assert hand.keypoints.shape == (21, 2) and hand.world_landmarks.shape == (21, 3)
    assert hand.presence < 0.5 and np.isfinite(hand.keypoints).all()
    assert hand.crops == front.settings.box_crops()
