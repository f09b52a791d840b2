"""The fit's analytic Jacobian (`handtex.fit_jacobian`) equals forward differences on the
embedded hand, with and without definition offsets and world landmarks, at bent poses and
non-zero shapes; assets it does not cover fall back to forward differences and still fit;
the core's BLAS limit (`handtex.blas`) holds process-wide."""

import dataclasses
import threading

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from handtex.assets import load_asset
from handtex.blas import limit_blas_threads
from handtex.camera import intrinsics
from handtex.fit import HandFitter, _Problem, project
from handtex.fit_jacobian import keypoint_frames
from handtex.hand_layer import axis_angle_to_matrix, forward
from handtex.pose_prior import sample_betas, sample_global_orient

K = intrinsics(12500.0, (320.0, 240.0))


@pytest.fixture(scope="module")
def asset():
    return load_asset()


def offsets(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(scale=0.004, size=(21, 3))


def problem(fitter: HandFitter, seed: int, world: bool):
    """A problem at a random bent pose and shape (not its optimum: residuals are non-zero)."""
    rng = np.random.default_rng(seed)
    go = axis_angle_to_matrix(sample_global_orient(rng))
    angles = fitter.prior.sample_angles(rng)
    betas = sample_betas(rng, scale=1.0)
    kp = forward(fitter.asset, go, fitter.prior.angles_to_rotmats(angles), betas, skin=False)
    t = np.array([0.05, -0.03, 3.5])
    kp2d = project(kp.keypoints + t, K) + rng.normal(scale=3.0, size=(21, 2))
    lm = kp.keypoints - kp.keypoints.mean(0) + rng.normal(scale=0.005, size=(21, 3))
    weights = rng.uniform(0.2, 1.0, 21)
    prob = _Problem(fitter, kp2d, K, weights, lm if world else None, 150.0, go)
    x = np.concatenate(
        [t + rng.normal(scale=0.01, size=3), np.zeros(3), angles.reshape(-1) * 0.8, betas * 0.5]
    )
    return prob, x, rng


@pytest.mark.parametrize("with_offsets", [False, True])
@pytest.mark.parametrize("world", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_analytic_jacobian_equals_forward_differences(asset, with_offsets, world, seed):
    fitter = HandFitter(asset, definition_offsets=offsets(seed) if with_offsets else None)
    assert fitter.keypoint_jacobian is not None
    prob, x, rng = problem(fitter, seed, world)
    irls2d, irls3d = rng.uniform(0.2, 1.0, 21), rng.uniform(0.2, 1.0, 21)
    analytic = prob.jacobian(x, prob.errors(x[None]), irls2d, irls3d)
    numeric = prob.jacobian_fd(x, irls2d, irls3d)
    assert analytic.shape == numeric.shape == (42 + (63 if world else 0) + 55, 61)
    # forward differences at step 1e-6 carry ~1e-7 of the largest entry in error
    np.testing.assert_allclose(analytic, numeric, atol=2e-6 * np.abs(numeric).max(), rtol=0)
    assert np.abs(analytic).max() > 1.0  # not trivially zero


def test_a_tip_on_two_bones_or_pose_correctives_fall_back_to_differences(asset):
    weights = asset.lbs_weights.copy()
    tip = asset.tip_vertex_ids[1]
    weights[tip] = 0.0
    weights[tip, [2, 3]] = 0.5  # the thumb's tip on two joints
    blended = dataclasses.replace(asset, lbs_weights=weights)
    assert keypoint_frames(blended, HandFitter(asset).bone_frames) is None
    corrective = dataclasses.replace(
        asset,
        posedirs=np.random.default_rng(0)
        .normal(scale=1e-4, size=(len(asset.vertices), 3, 135))
        .astype(np.float32),
    )
    for other in (blended, corrective):
        fitter = HandFitter(other)
        assert fitter.keypoint_jacobian is None
        prob, x, rng = problem(fitter, 3, world=True)
        irls = np.ones(21)
        np.testing.assert_array_equal(
            prob.jacobian(x, prob.errors(x[None]), irls, irls), prob.jacobian_fd(x, irls, irls)
        )


def test_the_analytic_fit_lands_where_the_differences_fit_does(asset):
    fitter = HandFitter(asset, definition_offsets=offsets(5))
    numeric = HandFitter(asset, definition_offsets=offsets(5))
    numeric.keypoint_jacobian = None
    prob, x, _ = problem(fitter, 4, world=True)
    start = fitter.prior.rotmats_to_angles(fitter.prior.angles_to_rotmats(x[6:51].reshape(15, 3)))
    assert np.allclose(start, x[6:51].reshape(15, 3))
    kp2d, world = prob.kp2d, prob.world
    a = fitter.fit(kp2d, K, world=world, weights=prob.w)
    b = numeric.fit(kp2d, K, world=world, weights=prob.w)
    assert a.residual_px_after < 0.5 * a.residual_px_before
    np.testing.assert_allclose(a.keypoints_2d, b.keypoints_2d, atol=0.05)


def blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_the_core_limits_blas_to_one_thread_process_wide():
    before = blas_threads()
    assert before, "numpy's BLAS is not visible to threadpoolctl"
    try:
        limit_blas_threads()
        assert set(blas_threads()) == {1}
        seen = []
        worker = threading.Thread(target=lambda: seen.extend(blas_threads()))
        worker.start()
        worker.join(10)
        assert set(seen) == {1}  # the service's worker threads run under it too
    finally:
        threadpool_limits(limits=max(before))
