"""service.batch.smoothing: the One Euro filter steadies a still signal, follows a moving one
faster the higher beta, keeps rotations rotations; a fit's first smoothed frame is the fit
itself (the re-posing and the left-hand mirroring agree with the fit's own)."""

import numpy as np
import pytest

from handtex.assets import load_asset
from handtex.camera import intrinsics
from handtex.fit import HandFitter
from handtex.hand_layer import axis_angle_to_matrix, forward
from service.batch.smoothing import (
    EuroGain,
    EuroSettings,
    HandSmoother,
    OneEuroFilter,
    blend_rotations,
)

DT = 1.0 / 30.0


def test_first_value_passes_and_a_constant_stays_constant():
    f = OneEuroFilter()
    x = np.array([[3.0, -2.0], [1.0, 5.0]])
    np.testing.assert_array_equal(f(x, 0.0), x)
    for i in range(1, 10):
        np.testing.assert_allclose(f(x, i * DT), x)


def test_noise_on_a_still_signal_is_reduced():
    rng = np.random.default_rng(0)
    noisy = 100.0 + rng.normal(0.0, 1.0, (300, 21, 2))
    f = OneEuroFilter(EuroSettings(min_cutoff=1.0, beta=5.0))
    out = np.stack([f(x, i * DT, unit=100.0) for i, x in enumerate(noisy)])
    raw_jitter = np.abs(np.diff(noisy, axis=0)).mean()
    smooth_jitter = np.abs(np.diff(out, axis=0)).mean()
    assert smooth_jitter < 0.3 * raw_jitter


def test_higher_beta_lags_less_on_a_ramp():
    ramp = [np.array([100.0 * i * DT]) for i in range(60)]  # 100 units per second

    def lag(beta):
        f = OneEuroFilter(EuroSettings(min_cutoff=1.0, beta=beta))
        out = [f(x, i * DT, unit=10.0) for i, x in enumerate(ramp)]
        return float(ramp[-1][0] - out[-1][0])

    assert 0.0 <= lag(5.0) < 0.5 * lag(0.0)


def test_rotation_blend_is_geodesic_and_stays_a_rotation():
    a = axis_angle_to_matrix(np.array([0.3, -1.2, 2.0]))
    b = axis_angle_to_matrix(np.array([-2.5, 0.4, 0.9]))
    np.testing.assert_allclose(blend_rotations(a, b, 0.0), a, atol=1e-12)
    np.testing.assert_allclose(blend_rotations(a, b, 1.0), b, atol=1e-9)
    half = blend_rotations(a, b, 0.5)
    np.testing.assert_allclose(half @ half.T, np.eye(3), atol=1e-12)
    # halfway: the same angle from both ends
    angle = lambda r: np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))  # noqa: E731
    assert angle(a.T @ half) == pytest.approx(angle(half.T @ b), abs=1e-9)


def test_shared_gain_rises_with_speed():
    slow, fast = EuroGain(EuroSettings(1.0, 5.0)), EuroGain(EuroSettings(1.0, 5.0))
    assert slow(0.0, 0.0) == 1.0  # the first value passes
    fast(0.0, 0.0)
    for i in range(1, 10):
        a_slow, a_fast = slow(0.01, i * DT), fast(3.0, i * DT)
    assert 0.0 < a_slow < a_fast < 1.0


def test_a_changing_array_shape_restarts_the_filter():
    f = OneEuroFilter()
    f(np.zeros(3), 0.0)
    np.testing.assert_array_equal(f(np.ones(4), DT), np.ones(4))


@pytest.fixture(scope="module")
def asset():
    return load_asset()


@pytest.mark.parametrize("side", ["right", "left"])
def test_first_smoothed_fit_is_the_fit(asset, side):
    fitter = HandFitter(asset)
    k = intrinsics(12500.0, (320.0, 240.0))
    rng = np.random.default_rng(2)
    hp = fitter.prior.angles_to_rotmats(fitter.prior.sample_angles(rng))
    out = forward(asset, axis_angle_to_matrix(np.array([0.2, 2.8, 0.1])), hp)
    kp = out.keypoints + np.array([0.02, -0.01, 3.5])
    kp2d = kp[:, :2] / kp[:, 2:] * 12500.0 + [320.0, 240.0]
    if side == "left":
        kp2d[:, 0] = 640.0 - kp2d[:, 0]
    world = (out.keypoints - out.keypoints.mean(0)) * ([-1, 1, 1] if side == "left" else 1)
    fitted = fitter.fit(kp2d, k, world=world, side=side)
    smoother = HandSmoother(asset, fitter.prior)
    first = smoother.smooth_fit(fitted, 0.0, k)
    np.testing.assert_allclose(first.vertices, fitted.vertices, atol=1e-7)
    np.testing.assert_allclose(first.keypoints_2d, fitted.keypoints_2d, atol=1e-5)
    np.testing.assert_allclose(first.hand_pose_rotmat, fitted.hand_pose_rotmat, atol=1e-9)
    # The next frame moved by 1 cm: the smoothed hand moves, by less.
    moved = fitter.fit(kp2d + [8.0, 0.0], k, world=world, side=side, init=fitted.params)
    second = smoother.smooth_fit(moved, 1.0 / 30.0, k)
    shift = (second.translation - fitted.translation)[0]
    assert 0.0 < abs(shift) < abs((moved.translation - fitted.translation)[0])
