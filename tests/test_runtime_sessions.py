"""handtex.runtime.models' onnxruntime sessions: the optimised-graph cache and the landmark
network's split crops, on the committed MediaPipe graphs (skips without them)."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

from handtex.runtime.models import (  # noqa: E402
    LANDMARK_FILE,
    PALM_FILE,
    cached_graph_path,
    load_frontend,
    onnx_session,
)

MODELS = Path(__file__).resolve().parents[1] / "models" / "mediapipe"
pytestmark = pytest.mark.skipif(
    not (MODELS / PALM_FILE).exists(), reason="MediaPipe ONNX graphs not built"
)


def _crops(n: int, size: int = 224) -> np.ndarray:
    return np.random.default_rng(n).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def test_cached_graph_is_written_once_then_read_with_the_same_outputs(tmp_path):
    path = MODELS / PALM_FILE
    images = _crops(2, 192)
    first = onnx_session(path, 1, cache_dir=tmp_path)
    cached = cached_graph_path(path, tmp_path)
    assert cached.is_file() and not list(tmp_path.glob("*.partial"))
    stamp = cached.stat().st_mtime_ns
    second = onnx_session(path, 1, cache_dir=tmp_path)
    assert cached.stat().st_mtime_ns == stamp  # read, not rewritten
    outs = first.run(None, {"image": images}), second.run(None, {"image": images})
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)
    # load_frontend reads the models' handtex.* metadata from the session: the cached graph
    # must keep it
    meta = dict(second.get_modelmeta().custom_metadata_map)
    assert meta["handtex.model"] == "palm_detection_full"


def test_an_unwritable_cache_still_gives_a_session(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    session = onnx_session(MODELS / PALM_FILE, 1, cache_dir=blocker / "cache")
    assert session.get_inputs()[0].name == "image"


def test_cache_key_follows_the_model_content(tmp_path):
    a = tmp_path / "a.onnx"
    a.write_bytes((MODELS / PALM_FILE).read_bytes())
    before = cached_graph_path(a, tmp_path)
    a.write_bytes((MODELS / LANDMARK_FILE).read_bytes())
    assert cached_graph_path(a, tmp_path) != before


def test_split_crops_give_the_batched_call_s_outputs():
    batched = load_frontend(MODELS, threads=2)
    split = load_frontend(MODELS, threads=2, split_crops=True)
    for n in (1, 2, 5):  # odd: the halves are 3 and 2
        crops = _crops(n)
        a, b = batched.landmarks(crops), split.landmarks(crops)
        assert a.keys() == b.keys()
        for key in a:
            assert a[key].shape == b[key].shape
            np.testing.assert_allclose(b[key], a[key], rtol=1e-5, atol=1e-4, err_msg=key)
