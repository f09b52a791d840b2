"""bench realism's scoring: mirroring a render into a left hand, the figures, the table."""

import numpy as np
import pytest

from bench.realism import keypoint_box, markdown, mirror_photo, summarise, write_sheet


def test_mirrored_keypoints_land_on_the_same_content():
    rng = np.random.default_rng(0)
    image = np.zeros((40, 60, 3), np.uint8)
    kp = rng.uniform([2, 2], [58, 38], (21, 2))
    px = np.floor(kp).astype(int)
    image[px[:, 1], px[:, 0]] = 255
    flipped, kp_m = mirror_photo(image, kp)
    pm = np.floor(kp_m).astype(int)
    assert (flipped[pm[:, 1], pm[:, 0]] == 255).all()
    assert flipped.flags["C_CONTIGUOUS"]


def _hand(kp: np.ndarray, side: str) -> dict:
    box = keypoint_box(kp)
    return {
        "keypoints": np.concatenate([kp, np.ones((21, 1))], 1),
        "side": side,
        "norm": float(np.max(box[2:] - box[:2])),
        "source": side,
    }


def _read(kp: np.ndarray, presence: float, right: float) -> dict:
    return {"default": {"keypoints": kp, "presence": presence, "right_score": right}}


def test_perfect_reads_score_one_and_shifted_reads_zero():
    rng = np.random.default_rng(1)
    kps = [rng.uniform(0, 100, (21, 2)) for _ in range(4)]
    sides = ["right", "left", "right", "left"]
    hands = [_hand(k, s) for k, s in zip(kps, sides, strict=True)]
    perfect = [_read(k, 0.9, 1.0 if s == "right" else 0.0) for k, s in zip(kps, sides, strict=True)]
    fig = summarise(perfect, hands)["default"]
    assert fig["all"]["pck@0.10"] == 1.0 and fig["handedness_accuracy"] == 1.0
    assert fig["presence_median"] == pytest.approx(0.9)
    assert fig["left"]["pck@0.05"] == 1.0
    # 0.2 of the box's longer side off, every side read wrong
    shifted = [
        _read(k + 0.2 * h["norm"], 0.1, 0.5 if s == "left" else 0.2)
        for k, h, s in zip(kps, hands, sides, strict=True)
    ]
    fig = summarise(shifted, hands)["default"]
    assert fig["all"]["pck@0.15"] == 0.0 and fig["handedness_accuracy"] == 0.0
    assert fig["presence_above_threshold"] == 0.0


def test_markdown_has_a_row_per_configuration_and_the_real_photos(tmp_path):
    figs = {
        "default": {
            "all": {"pck@0.05": 0.1, "pck@0.10": 0.2, "pck@0.15": 0.3},
            "presence_median": 0.5,
            "presence_q10_q50_q90": [0.1, 0.5, 0.9],
            "presence_above_threshold": 0.5,
            "handedness_accuracy": 0.7,
        }
    }
    figs["one_pass"] = figs["default"]
    machine = {"cpu": "x", "cores": 2, "onnxruntime": "1", "loadavg_1_5_15": None}
    report = {
        "configs": {
            "baseline": {**figs, "renders": 10, "sheet": "a.png"},
            "+views": {**figs, "renders": 10, "sheet": "b.png"},
        },
        "real": {**figs, "hands": 18},
        "seed": 1,
        "command": "python -m bench realism",
        "machine": machine,
    }
    text = markdown(report)
    assert "| renders: baseline | 10 | 0.100 | 0.200 |" in text
    assert "| renders: +views |" in text and "| real photos (realhands-dev) | 18 |" in text
    write_sheet([np.zeros((160, 160, 3), np.uint8)] * 3, tmp_path / "s.png", columns=2)
    assert (tmp_path / "s.png").stat().st_size > 0


def test_definition_offsets_recover_a_known_hand_frame_offset():
    from scipy.spatial.transform import Rotation

    from bench.realism import definition_offsets, moved_keypoints

    rng = np.random.default_rng(4)
    truth = rng.normal(0.0, 0.008, (21, 3))  # metres, hand frame
    geometry, reads, norms = [], [], []
    k = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    for _ in range(30):
        rot = Rotation.random(random_state=rng).as_matrix()
        kp3d = rng.normal(0, 0.04, (21, 3)) + [0.0, 0.0, 0.5]
        geometry.append((kp3d, rot, k))
        reads.append(moved_keypoints(kp3d, rot, k, truth))
        norms.append(150.0)
    found = definition_offsets(geometry, reads, norms)
    np.testing.assert_allclose(found, truth, atol=5e-4)  # linearised: sub-millimetre
