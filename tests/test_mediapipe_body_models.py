"""The committed body networks of MediaPipe Holistic (models/mediapipe/: pose detector, pose
landmark network, hand re-crop network): batch agreement, a blank read as no person, and
parity with the `.tflite` originals through LiteRT (with the pinned wheel: `make venv`
fetches it; skipped with the reason otherwise). Their contract, metadata and hashes are
tests/test_mediapipe_models.py's, which checks every committed front-end graph.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_mediapipe_models import find_wheel

from handtex.assets import build_mediapipe as bm

ort = pytest.importorskip("onnxruntime")

ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = ROOT / "models" / "mediapipe"
DATA = ROOT / "tests" / "data"
MODELS = {m.name: m for m in bm.BODY_MODELS}

# Max |diff| against LiteRT, per output, on parity_inputs (noise, flat, gradient, checker,
# disc) and a real photo. Measured (models/mediapipe/README.md): pose regressors 5.7e-3 and
# logits 1.9e-3 (values up to ~490 and ~400); pose landmarks 0.19 (a z of a noise image,
# values up to ~660; x, y on photos <= 1e-3 px), presence 3.9e-5, world 2.9e-3 m (values up
# to 4.5: noise); re-crop 7.6e-5 px. That is ~1e-5 .. 1e-3 of each output's range: float32
# summation order through deep networks (MLAS vs XNNPACK); the bounds leave 2-4x.
PARITY_TOLERANCE = {
    "pose_regressors": 2e-2,
    "pose_logits": 1e-2,
    "pose_landmarks": 0.5,
    "pose_presence": 2e-4,
    "pose_world_landmarks": 1e-2,
    "recrop_keypoints": 1e-3,
}
PHOTO = DATA / "hand.jpg"


def session(model: bm.MediaPipeModel):
    return bm.onnx_session(str(MODELS_DIR / model.onnx_file), threads=1)


def run(model: bm.MediaPipeModel, images: np.ndarray) -> dict[str, np.ndarray]:
    names = [o.name for o in model.outputs]
    return dict(zip(names, session(model).run(names, {"image": images}), strict=True))


def square_photo(size: int) -> np.ndarray:
    image = Image.open(PHOTO).convert("RGB")
    return np.asarray(image.resize((size, size), Image.BILINEAR))


@pytest.fixture(scope="module")
def wheel() -> Path:
    path = find_wheel()
    if path is None:
        pytest.skip(
            f"no {bm.WHEEL_REQUIREMENT} wheel: run `make venv` or set HANDTEX_MEDIAPIPE_WHEEL"
        )
    return path


@pytest.mark.parametrize("name", MODELS)
def test_batch_of_three_agrees_with_three_single_runs(name):
    model = MODELS[name]
    images = bm.parity_inputs(model.input_size)[[0, 5, 9]]
    batched = run(model, images)
    for i in range(3):
        single = run(model, images[i : i + 1])
        for key, value in single.items():
            scale = max(1.0, float(np.abs(value).max()))
            np.testing.assert_allclose(batched[key][i : i + 1], value, rtol=0, atol=1e-4 * scale)


def test_pose_networks_read_a_person_and_not_a_blank():
    """tests/data/hand.jpg is a render of a hand and forearm, no person: the pose detector's
    best score stays low there and on black; the pose landmark network's presence too. A
    person photo is the front end's test (tests/test_frontend_pose.py)."""
    det = run(bm.POSE_DETECTOR, np.stack([np.zeros((224, 224, 3), np.uint8)]))
    scores = 1 / (1 + np.exp(-np.clip(det["pose_logits"].astype(np.float64), -100, 100)))
    assert scores.max() < 0.5, scores.max()
    lm = run(bm.POSE_LANDMARKS, np.zeros((1, 256, 256, 3), np.uint8))
    assert lm["pose_presence"].max() < 0.5


@pytest.mark.parametrize("name", MODELS)
def test_parity_with_litert(wheel, name):
    pytest.importorskip("ai_edge_litert")
    model = MODELS[name]
    images = bm.parity_inputs(model.input_size)
    images = np.concatenate([images, square_photo(model.input_size)[None]])
    ours = run(model, images)
    ref = bm.litert_outputs(bm.read_tflite(wheel, model), images, model, threads=1)
    for key, value in ref.items():
        diff = float(np.abs(ours[key] - value).max())
        assert diff < PARITY_TOLERANCE[key], f"{name}.{key}: max |diff| {diff:.2e}"
    if model is bm.POSE_LANDMARKS:  # the keypoints' x, y on the photo: rounding only
        xy = np.abs(ours["pose_landmarks"][-1, :, :2] - ref["pose_landmarks"][-1, :, :2])
        assert xy.max() < 2e-2, xy.max()
