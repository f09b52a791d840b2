"""service.batch on short clips the test writes with OpenCV (the committed photo moved and
turned, the same photo still with fresh noise per frame, our hand rendered turning), on the
committed models: tracking runs the detector once, the detector-every-frame mode on every
frame, per-frame JSON lines and the overlay video, identities, smoothing lowers the jitter
of a still hand, the texture fills in as the hand turns, and a broken video is reported."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from bench.batch import moving_frames, still_frames, turning_frames, write_video
from service.batch.__main__ import main
from service.batch.runner import BatchConfig, Worker
from service.batch.video import VideoSettings, process_video

DATA = Path(__file__).parent / "data"
FRAMES = 10
ARGS = ["--threads", "1", "--no-progress"]


@pytest.fixture(scope="module")
def photo():
    return np.asarray(Image.open(DATA / "hand.jpg").convert("RGB"))


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    return Worker(BatchConfig(out=tmp_path_factory.mktemp("unused"), threads=1)).pipeline


@pytest.fixture(scope="module")
def moving(photo, tmp_path_factory):
    return write_video(
        tmp_path_factory.mktemp("clips") / "moving.mp4", moving_frames(photo, FRAMES)
    )


def lines_of(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_a_clip_is_tracked_with_one_detector_call(moving, tmp_path):
    out = tmp_path / "out"
    assert main([str(moving), "--out", str(out), "--video-out", *ARGS]) == 0
    report = json.loads((out / "moving.json").read_text())
    assert report["frames"] == FRAMES
    assert report["tracker"]["detector_calls"] == 1
    assert report["tracker"]["tracking_crops"] == FRAMES - 1
    lines = lines_of(out / "moving.jsonl")
    assert [ln["frame"] for ln in lines] == list(range(FRAMES))
    assert [ln["detector"] for ln in lines] == [True] + [False] * (FRAMES - 1)
    assert all([h["track_id"] for h in ln["hands"]] == [0] for ln in lines)
    # The hand follows the clip's motion: its box centre moves with the shift (+-40 px).
    xs = [np.mean(ln["hands"][0]["keypoints_2d"], 0)[0] for ln in lines]
    assert np.ptp(xs) > 30
    cap = cv2.VideoCapture(str(out / "moving_overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == FRAMES
    cap.release()
    for suffix in ("_track0.glb", "_track0.obj", "_track0_texture.png"):
        assert (out / f"moving{suffix}").is_file()
    coverage = [ln["hands"][0]["texture_coverage"] for ln in lines]
    assert all(b >= a for a, b in zip(coverage, coverage[1:], strict=False))


def test_detector_on_every_frame_without_tracking(moving, pipeline, tmp_path):
    record = process_video(
        moving, "m", tmp_path, pipeline, "auto", "one", ("json",), VideoSettings(track=False)
    )
    report = json.loads((tmp_path / "m.json").read_text())
    assert record.frames == FRAMES and report["tracker"]["detector_calls"] == FRAMES
    assert report["tracker"]["tracking_crops"] == 0
    assert {h["track_id"] for ln in lines_of(tmp_path / "m.jsonl") for h in ln["hands"]} == {0}


def jitter(lines: list[dict]) -> float:
    kps = np.array([ln["hands"][0]["keypoints_2d"] for ln in lines if ln["hands"]])
    return float(np.linalg.norm(np.diff(kps, axis=0), axis=-1).mean())


def test_smoothing_steadies_a_still_hand(photo, pipeline, tmp_path):
    clip = write_video(tmp_path / "still.mp4", still_frames(photo, 12, noise=4.0))
    values = {}
    for smooth in (True, False):
        out = tmp_path / str(smooth)
        process_video(
            clip, "s", out, pipeline, "auto", "one", ("json",), VideoSettings(smooth=smooth)
        )
        values[smooth] = jitter(lines_of(out / "s.jsonl"))
    assert values[True] < 0.7 * values[False], values


def test_the_texture_fills_in_as_the_hand_turns(photo, pipeline, tmp_path):
    clip = write_video(tmp_path / "turn.mp4", turning_frames(pipeline, photo, 8, 150.0))
    process_video(clip, "t", tmp_path, pipeline, "auto", "one", ("json",), VideoSettings())
    coverage = [
        ln["hands"][0]["texture_coverage"]
        for ln in lines_of(tmp_path / "t.jsonl")
        if ln["hands"] and ln["hands"][0]["track_id"] == 0
    ]
    assert len(coverage) >= 6
    assert coverage[-1] > 1.5 * coverage[0], coverage


def test_a_broken_video_is_reported_and_skipped(moving, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "broken.mp4").write_bytes(b"\x00" * 4096)
    (folder / "good.mp4").write_bytes(moving.read_bytes())
    out = tmp_path / "out"
    assert main([str(folder), "--out", str(out), "--max-frames", "3", *ARGS]) == 1
    summary = json.loads((out / "summary.json").read_text())
    (fail,) = summary["failures"]
    assert fail["path"].endswith("broken.mp4") and "OpenCV cannot open" in fail["reason"]
    assert summary["done"] == 1 and summary["frames"] == 3


def test_two_hands_keep_their_ids_and_sides(photo, pipeline, tmp_path):
    # The hand's band of the photo above its mirror image (640 x 480): a right hand at the
    # top, a left hand at the bottom, both as large as in the photo.
    pair = [
        np.concatenate([f[100:340], f[100:340, ::-1]], 0)
        for f in moving_frames(photo, 6, shift=10.0)
    ]
    clip = write_video(tmp_path / "pair.mp4", pair)
    process_video(clip, "p", tmp_path, pipeline, "auto", "all", ("json",), VideoSettings())
    lines = lines_of(tmp_path / "p.jsonl")
    first = None
    for line in lines:
        hands = {h["track_id"]: h for h in line["hands"]}
        assert sorted(hands) == [0, 1], line["frame"]
        by_y = sorted(hands.values(), key=lambda h: np.mean(h["keypoints_2d"], 0)[1])
        assert [h["side"] for h in by_y] == ["right", "left"]
        assert np.mean(by_y[0]["keypoints_2d"], 0)[1] < 240 < np.mean(by_y[1]["keypoints_2d"], 0)[1]
        ids = [h["track_id"] for h in by_y]
        first = first or ids
        assert ids == first  # the same hand keeps its id
    report = json.loads((tmp_path / "p.json").read_text())
    assert report["tracker"]["detector_calls"] == 1 and len(report["tracks"]) == 2
