"""handtex.runtime.models' onnxruntime sessions: the optimised-graph cache, the landmark
network's split crops and the spinning twins of `spinning="alone"`, on the committed
MediaPipe graphs (skips without them)."""

import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

from handtex.runtime.models import (  # noqa: E402
    LANDMARK_FILE,
    PALM_FILE,
    LoadAwareSession,
    Traffic,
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


class _Recorder:
    """A stand-in session that answers with its own name."""

    def __init__(self, name: str) -> None:
        self.name = name

    def run(self, output_names, input_feed, run_options=None):
        return [self.name]

    def get_inputs(self):
        return [self.name + " inputs"]


def test_load_aware_session_spins_only_while_one_request_computes():
    traffic = Traffic()
    session = LoadAwareSession(_Recorder("quiet"), _Recorder("eager"), traffic)
    assert session.run(None, {}) == ["eager"]  # outside any request (the batch door)
    with traffic.request():
        assert session.run(None, {}) == ["eager"]
        with traffic.request():  # a second request computing: the cores are shared
            assert session.run(None, {}) == ["quiet"]
        assert session.run(None, {}) == ["eager"]
    assert session.get_inputs() == ["quiet inputs"]  # the graph's description: either one's


def test_traffic_counts_requests_across_threads():
    traffic, entered, leave = Traffic(), threading.Event(), threading.Event()

    def other_request():
        with traffic.request():
            entered.set()
            leave.wait(5)

    thread = threading.Thread(target=other_request)
    thread.start()
    assert entered.wait(5)
    with traffic.request():
        assert not traffic.alone
    leave.set()
    thread.join(5)
    assert traffic.alone


def test_spinning_twin_reads_the_cached_graph_and_gives_the_same_outputs(tmp_path):
    path, traffic = MODELS / PALM_FILE, Traffic()
    session = onnx_session(path, 2, cache_dir=tmp_path, traffic=traffic)
    assert isinstance(session, LoadAwareSession)
    assert len(list(tmp_path.glob("*.ort.onnx"))) == 1 and not list(tmp_path.glob("*.partial"))
    spins = [
        s.get_session_options().get_session_config_entry("session.intra_op.allow_spinning")
        for s in (session.quiet, session.eager)
    ]
    assert spins == ["0", "1"]
    stop = session.eager.get_session_options().get_session_config_entry(
        "session.force_spinning_stop"
    )
    assert stop == "1"  # spin within a run only: idle pools would take the next graph's cores
    images = _crops(2, 192)
    alone = session.run(None, {"image": images})
    with traffic.request(), traffic.request():
        shared = session.run(None, {"image": images})
    for a, b in zip(alone, shared, strict=True):
        np.testing.assert_array_equal(a, b)
    assert dict(session.get_modelmeta().custom_metadata_map)["handtex.model"] == (
        "palm_detection_full"
    )


def test_one_thread_sessions_get_no_spinning_twin():
    session = onnx_session(MODELS / PALM_FILE, 1, traffic=Traffic())
    assert not isinstance(session, LoadAwareSession)
