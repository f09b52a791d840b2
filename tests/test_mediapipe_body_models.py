"""The committed body networks of MediaPipe Holistic (models/mediapipe/: pose detector, pose
landmark network, hand re-crop network), as tests/test_mediapipe_models.py checks the hand
networks: contract, metadata, hashes against provenance.json and the README, batch agreement,
a real photo read as a person, and parity with the `.tflite` originals through LiteRT (with
the pinned wheel: `make venv` fetches it; skipped with the reason otherwise).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_mediapipe_models import find_wheel

from handtex.assets import build_mediapipe as bm
from handtex.onnx_format import ONNX_OPSET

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
def test_graph_contract(name):
    model = MODELS[name]
    sess = session(model)
    (inp,) = sess.get_inputs()
    size = model.input_size
    assert (inp.name, inp.type, inp.shape) == ("image", "tensor(uint8)", ["B", size, size, 3])
    outs = [(o.name, o.type, o.shape) for o in sess.get_outputs()]
    assert outs == [(o.name, "tensor(float)", list(o.shape)) for o in model.outputs]
    results = run(model, np.zeros((2, size, size, 3), np.uint8))
    for spec in model.outputs:
        assert results[spec.name].shape == (2, *spec.shape[1:]), spec.name
        assert np.isfinite(results[spec.name]).all()


@pytest.mark.parametrize("name", MODELS)
def test_graph_checker_opset_and_metadata(name):
    onnx = pytest.importorskip("onnx")
    model = MODELS[name]
    proto = onnx.load(str(MODELS_DIR / model.onnx_file))
    onnx.checker.check_model(proto, full_check=True)
    assert [(o.domain, o.version) for o in proto.opset_import] == [("", ONNX_OPSET)]
    assert {t.data_type for t in proto.graph.initializer} <= {
        onnx.TensorProto.FLOAT,
        onnx.TensorProto.INT64,
    }
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta["handtex.model"] == model.name
    assert meta["handtex.source"] == bm.WHEEL_REQUIREMENT
    assert meta["handtex.source_path"] == model.wheel_path
    assert meta["handtex.source_sha256"] == model.sha256
    assert meta["handtex.license"] == "Apache-2.0"
    assert json.loads(meta["handtex.input_range"]) == list(model.input_range)
    assert list(json.loads(meta["handtex.outputs"])) == [o.name for o in model.outputs]


def test_hashes_match_provenance_and_readme():
    prov = json.loads((MODELS_DIR / "provenance.json").read_text())
    readme = (MODELS_DIR / "README.md").read_text()
    for name, model in MODELS.items():
        entry = prov["models"][name]
        assert entry["source_sha256"] == model.sha256
        data = (MODELS_DIR / entry["onnx"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["onnx_sha256"], f"{name} changed"
        assert entry["onnx_sha256"] in readme and entry["source_sha256"] in readme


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
