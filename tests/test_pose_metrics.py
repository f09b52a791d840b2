"""Pose metrics on hand-computed cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handtex.pose_metrics import f_score, mpjpe, pa_mpjpe, pck, procrustes_align


def test_pck_counts_per_joint_and_ignores_low_confidence():
    gt = np.zeros((2, 2, 2))
    pred = np.zeros((2, 2, 2))
    pred[0, 0] = [3.0, 4.0]  # error 5 px, normaliser 100 -> 0.05: not < 0.05
    pred[1, 0] = [0.0, 4.0]  # 0.04: correct at 0.05
    pred[0, 1] = [0.0, 12.0]  # 0.12: correct at 0.15 only
    conf = np.array([[1.0, 1.0], [1.0, 0.2]])  # joint 1 of sample 1 does not count
    out = pck(pred, gt, conf, np.array([100.0, 100.0]))
    # joint 0: 1/2 at 0.05, 2/2 at 0.10; joint 1: 0/1 at 0.05 and 0.10, 1/1 at 0.15
    assert out[0.05] == pytest.approx((0.5 + 0.0) / 2)
    assert out[0.10] == pytest.approx((1.0 + 0.0) / 2)
    assert out[0.15] == pytest.approx((1.0 + 1.0) / 2)
    only_sample0 = pck(
        pred, gt, conf, np.array([100.0, 100.0]), select=np.array([[True, True], [False, False]])
    )
    assert only_sample0[0.10] == pytest.approx((1.0 + 0.0) / 2)


def test_procrustes_undoes_a_similarity_transform():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(3, 21, 3))
    rot = Rotation.random(3, random_state=1).as_matrix()
    pred = 1.7 * np.einsum("nij,npj->npi", rot, gt) + rng.normal(size=(3, 1, 3))
    np.testing.assert_allclose(procrustes_align(pred, gt), gt, atol=1e-9)
    np.testing.assert_allclose(pa_mpjpe(pred, gt), 0.0, atol=1e-9)
    assert (mpjpe(pred, gt) > 0.1).all()


def test_procrustes_does_not_reflect():
    gt = np.random.default_rng(2).normal(size=(1, 30, 3))
    mirrored = gt * np.array([-1.0, 1.0, 1.0])
    aligned = procrustes_align(mirrored, gt)
    # The best proper rotation cannot undo a reflection: some error remains.
    assert pa_mpjpe(mirrored, gt)[0] > 0.1
    assert np.isfinite(aligned).all()


def test_mpjpe_hand_computed():
    gt = np.zeros((1, 2, 3))
    pred = np.array([[[0.0, 0.0, 2.0], [0.0, 4.0, 0.0]]])
    assert mpjpe(pred, gt)[0] == pytest.approx(3.0)


def test_f_score_hand_computed():
    gt = np.array([[[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]]])
    pred = gt.copy()
    pred[0, 3] = [3.0, 0.5, 0]  # one point 0.5 away
    # At 0.3: precision 3/4 (the moved point is 0.5 from everything), recall 3/4.
    assert f_score(pred, gt, 0.3, align=False)[0] == pytest.approx(0.75)
    assert f_score(pred, gt, 0.6, align=False)[0] == pytest.approx(1.0)
    assert f_score(gt, gt, 1e-6)[0] == pytest.approx(1.0)
