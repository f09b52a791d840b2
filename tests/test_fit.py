"""The fit (`handtex.fit`): recovers a known synthetic hand from its own keypoints, from the
landmark initialiser and from a mean-hand start; robust to an outlier; confidence weights
count; joint limits hold; left hands mirror."""

import numpy as np
import pytest

from handtex.assets import load_asset
from handtex.camera import intrinsics
from handtex.fit import (
    FitSettings,
    HandFitter,
    HandParams,
    hand_keypoints_2d,
    project,
    solve_translation,
)
from handtex.hand_layer import axis_angle_to_matrix, forward
from handtex.mirror import mirror_points
from handtex.pose_metrics import pa_mpjpe
from handtex.pose_prior import sample_betas, sample_global_orient

WIDTH, HEIGHT = 640, 480
FOCAL = 5000.0 / 256.0 * WIDTH  # the service's full-image focal
K = intrinsics(FOCAL, (WIDTH / 2.0, HEIGHT / 2.0))


@pytest.fixture(scope="module")
def asset():
    return load_asset()


@pytest.fixture(scope="module")
def fitter(asset):
    return HandFitter(asset)


def synthetic_hand(fitter, seed):
    """A hand from the prior at 3-4 m (about 150-250 px): truth, 2D keypoints, world."""
    rng = np.random.default_rng(seed)
    go = axis_angle_to_matrix(sample_global_orient(rng))
    hp = fitter.prior.angles_to_rotmats(fitter.prior.sample_angles(rng))
    betas = sample_betas(rng, scale=0.7)
    out = forward(fitter.asset, go, hp, betas)
    t = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08), rng.uniform(3.0, 4.0)])
    kp = out.keypoints + t
    world = out.keypoints - out.keypoints.mean(0)
    return dict(
        params=HandParams(go, hp, betas, t),
        kp=kp,
        kp2d=project(kp, K),
        world=world,
        verts=out.vertices + t,
    )


def px(a, b):
    return np.linalg.norm(a - b, axis=-1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_a_synthetic_hand_from_the_landmark_initialiser(fitter, seed):
    h = synthetic_hand(fitter, seed)
    res = fitter.fit(h["kp2d"], K, world=h["world"])
    assert px(res.keypoints_2d, h["kp2d"]).mean() < 1.0
    assert res.residual_px_after < 1.0 and res.residual_box_after < 0.01
    assert pa_mpjpe(res.keypoints[None], h["kp"][None])[0] < 0.002
    assert pa_mpjpe(res.vertices[None], h["verts"][None])[0] < 0.003
    assert res.vertices.shape == (fitter.asset.num_vertices, 3) and res.hand_pose.shape == (15, 3)
    np.testing.assert_allclose(axis_angle_to_matrix(res.hand_pose), res.hand_pose_rotmat, atol=1e-9)
    assert res.iterations >= 1 and res.ms > 0


def test_recovers_from_a_mean_hand_start(fitter):
    """The regressor's case: a near-mean hand, orientation off by ~25 degrees."""
    h = synthetic_hand(fitter, 3)
    go = axis_angle_to_matrix(np.array([0.25, -0.2, 0.25])) @ h["params"].global_orient
    rest = forward(fitter.asset, go, np.zeros((15, 3)), None, skin=False).keypoints
    t = solve_translation(rest, h["kp2d"], K, np.ones(21))
    init = HandParams(go, np.zeros((15, 3)), np.zeros(10), t)
    res = HandFitter(fitter.asset, FitSettings(max_iterations=30)).fit(
        h["kp2d"], K, world=h["world"], init=init
    )
    assert res.residual_px_before > 10.0
    assert px(res.keypoints_2d, h["kp2d"]).mean() < 1.0
    assert pa_mpjpe(res.keypoints[None], h["kp"][None])[0] < 0.003


def test_an_outlier_keypoint_is_discounted_by_the_robust_loss(fitter):
    h = synthetic_hand(fitter, 4)
    kp2d = h["kp2d"].copy()
    box = np.ptp(kp2d, axis=0).max()
    kp2d[8] += 0.5 * box  # index tip half a box away
    others = np.arange(21) != 8
    robust = fitter.fit(kp2d, K, world=h["world"])
    plain = HandFitter(fitter.asset, FitSettings(robust_2d=1e6, robust_3d=1e6)).fit(
        kp2d, K, world=h["world"]
    )
    err_robust = px(robust.keypoints_2d, h["kp2d"])[others].mean()
    err_plain = px(plain.keypoints_2d, h["kp2d"])[others].mean()
    assert err_robust < 1.5 and err_robust < 0.5 * err_plain


def test_a_zero_weight_keypoint_is_ignored(fitter):
    h = synthetic_hand(fitter, 5)
    weights = np.ones(21)
    weights[12] = 0.0
    init = fitter.init_from_landmarks(h["world"], h["kp2d"], K)
    a, b = h["kp2d"].copy(), h["kp2d"].copy()
    a[12] += 300.0
    b[12] -= 100.0
    fit_a = fitter.fit(a, K, weights=weights, init=init)
    fit_b = fitter.fit(b, K, weights=weights, init=init)
    np.testing.assert_allclose(fit_a.vertices, fit_b.vertices, atol=1e-9)
    assert px(fit_a.keypoints_2d, h["kp2d"])[weights > 0].mean() < 1.5


def test_joint_limits_hold(fitter):
    """Keypoints of a hand bent beyond its limits: the fitted angles stay inside them."""
    rng = np.random.default_rng(6)
    angles = fitter.prior.sample_angles(rng)
    angles[[1, 4, 7, 10], 0] = np.deg2rad(150.0)  # PIPs beyond their 110 degrees
    angles[0, 1] = np.deg2rad(-50.0)  # index MCP spread beyond 22 degrees
    go = axis_angle_to_matrix(np.array([0.3, 0.2, -0.1]))
    kp = forward(
        fitter.asset, go, fitter.prior.angles_to_rotmats(angles), None, skin=False
    ).keypoints + np.array([0.0, 0.0, 3.0])
    world = kp - kp.mean(0)
    res = fitter.fit(project(kp, K), K, world=world)
    lo, hi = fitter.prior.limits[..., 0], fitter.prior.limits[..., 1]
    assert (res.angles >= lo - 1e-9).all() and (res.angles <= hi + 1e-9).all()
    assert np.isclose(res.angles[1, 0], hi[1, 0])  # held at the limit it was pushed past
    np.testing.assert_allclose(
        fitter.prior.angles_to_rotmats(res.angles), res.hand_pose_rotmat, atol=1e-9
    )
    assert (np.abs(res.betas) <= 3.0).all()


def test_left_hands_fit_in_the_photos_frame(fitter):
    """A left hand is the mirrored right hand: its fit is the mirror of the right one's."""
    h = synthetic_hand(fitter, 7)
    right = fitter.fit(h["kp2d"], K, world=h["world"])
    kp_left = mirror_points(h["kp"])
    kp2d_left = project(kp_left, K)  # = 2 cx - u, v
    np.testing.assert_allclose(kp2d_left[:, 0], WIDTH - h["kp2d"][:, 0], atol=1e-9)
    left = fitter.fit(kp2d_left, K, world=mirror_points(h["world"]), side="left")
    assert left.side == "left"
    np.testing.assert_allclose(left.vertices, mirror_points(right.vertices), atol=1e-6)
    assert px(left.keypoints_2d, kp2d_left).mean() < 1.0
    np.testing.assert_allclose(left.translation, mirror_points(right.translation), atol=1e-9)
    # Its parameters are the left hand's own (un-mirrored, as the service returns them):
    out = forward(
        fitter.asset,
        left.params.mirrored().global_orient,
        left.params.mirrored().hand_pose,
        left.betas,
    )
    np.testing.assert_allclose(
        mirror_points(out.vertices + mirror_points(left.translation)), left.vertices, atol=1e-9
    )
    # An init given in the left hand's frame (e.g. the service's un-mirrored regressor output).
    init = fitter.init_from_landmarks(mirror_points(h["world"]), kp2d_left, K, side="left")
    again = fitter.fit(kp2d_left, K, world=mirror_points(h["world"]), init=init, side="left")
    np.testing.assert_allclose(again.vertices, left.vertices, atol=1e-6)


@pytest.mark.parametrize("side", ["right", "left"])
def test_hand_keypoints_2d_of_a_fits_parameters_are_its_keypoints(fitter, side):
    """Parameters in the photo's frame for `side` project to the keypoints the fit reports."""
    h = synthetic_hand(fitter, 3)
    kp2d, world = h["kp2d"], h["world"]
    if side == "left":
        kp2d, world = project(mirror_points(h["kp"]), K), mirror_points(world)
    fit = fitter.fit(kp2d, K, world=world, side=side)
    np.testing.assert_allclose(
        hand_keypoints_2d(fitter.asset, fit.params, K, side), fit.keypoints_2d, atol=1e-9
    )


def test_bounds_about_the_straight_finger_reach_a_straight_hand_that_the_rest_bounds_do_not(
    asset,
):
    rest = HandFitter(asset, FitSettings(pose_neutral="rest"))
    straight = HandFitter(asset)  # the default
    np.testing.assert_allclose(straight.lower[6:51], straight.prior.limits[..., 0].reshape(-1))
    # A flat, straight hand (every finger bone continues its parent's) seen from the front.
    hp = straight.prior.angles_to_rotmats(straight.prior.neutral)
    go = axis_angle_to_matrix(np.array([np.pi / 2, 0.0, 0.0]))
    out = forward(asset, go, hp, np.zeros(10))
    t = np.array([0.0, 0.0, 3.5])
    kp2d = project(out.keypoints + t, K)
    world = out.keypoints - out.keypoints.mean(0)
    errors = {}
    for name, f in (("rest", rest), ("straight", straight)):
        res = f.fit(kp2d, K, world=world)
        errors[name] = 1000.0 * float(pa_mpjpe(res.keypoints[None], out.keypoints[None])[0])
    # The rest bounds hold the index PIP 7 degrees short of straight (and the ring finger
    # and the thumb's IP sideways); the straight bounds let the fit reach the hand (0.19 mm
    # against 0.81 when measured).
    assert errors["straight"] < 0.5
    assert errors["rest"] > 3.0 * errors["straight"]


def test_an_unknown_pose_neutral_is_refused(asset):
    with pytest.raises(ValueError, match="neutral"):
        HandFitter(asset, FitSettings(pose_neutral="bent"))
