"""Evaluation metrics (HaMeR's PCK protocol, FreiHAND's 3D protocol) on hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from training.stages.evaluate import keypoint_box_side, pose_metrics


def rows(n=2, shift=None, visible=None):
    rng = np.random.default_rng(0)
    gt2d = np.concatenate([rng.uniform(50, 150, (n, 21, 2)), np.ones((n, 21, 1))], -1)
    gt2d[:, 0, :2], gt2d[:, 1, :2] = 50.0, 150.0  # every box is 100 x 100 px
    kp2d = gt2d[..., :2].copy()
    if shift is not None:
        kp2d += shift
    gt3d = np.concatenate([rng.normal(0, 0.05, (n, 21, 3)), np.ones((n, 21, 1))], -1)
    verts = rng.normal(0, 0.05, (n, 30, 3))
    vis = np.ones((n, 21), bool) if visible is None else visible
    return {
        "kp2d": list(kp2d),
        "gt2d": list(gt2d),
        "visible": list(vis),
        "joints": list(gt3d[..., :3] * 2 + 1),
        "gt3d": list(gt3d),  # a similarity of gt
        "verts": list(verts),
        "gt_verts": list(verts),
    }


def test_box_side_uses_confident_keypoints():
    kp = np.array([[[0, 0, 1], [30, 10, 1], [500, 500, 0]]], np.float32)
    assert keypoint_box_side(kp)[0] == 30


def test_perfect_prediction():
    table = {r["subset"]: r for r in pose_metrics(rows())}
    assert table["all"]["pck@0.05"] == 1.0
    assert table["all"]["pa_mpjpe_mm"] == pytest.approx(0, abs=1e-6)  # Procrustes undoes it
    assert table["all"]["pa_mpvpe_mm"] == pytest.approx(0, abs=1e-6)
    assert table["all"]["f@5mm"] == 1.0
    assert np.isnan(table["occluded"]["pck@0.05"])  # no occluded keypoint at all


def test_pck_thresholds_and_subsets():
    shift = np.zeros((2, 21, 2))
    shift[:, 5, 0] = 7.0  # 0.07 x the 100 px box: wrong at 0.05, right at 0.10
    shift[:, 6, 0] = 12.0  # right only at 0.15
    visible = np.ones((2, 21), bool)
    visible[:, 5] = False  # joint 5 is the only occluded one
    table = {r["subset"]: r for r in pose_metrics(rows(shift=shift, visible=visible))}
    assert table["all"]["pck@0.05"] == pytest.approx(19 / 21)
    assert table["all"]["pck@0.10"] == pytest.approx(20 / 21)
    assert table["all"]["pck@0.15"] == 1.0
    assert table["occluded"]["pck@0.05"] == 0.0 and table["occluded"]["pck@0.10"] == 1.0
    assert table["visible"]["pck@0.10"] == pytest.approx(19 / 20)
    assert table["occluded"]["count"] == 2


def test_mean_regressor_reference_is_evaluated_without_a_checkpoint(tmp_path):
    import json

    from training.config import from_dict
    from training.stages import evaluate

    cfg = from_dict(
        evaluate.Config,
        {"regressor": "mean:tiny", "heldout_count": 4, "batch_size": 4, "threads": 1},
    )
    flat = evaluate.run(cfg, tmp_path / "evaluate")
    table = json.loads((tmp_path / "evaluate/metrics.json").read_text())["synthetic"]
    assert [r["subset"] for r in table] == ["all", "visible", "occluded"]
    assert 0.0 <= flat["synthetic/all/pck@0.10"] <= 1.0
    assert flat["synthetic/all/pa_mpjpe_mm"] > 0  # the mean hand is not every held-out pose
