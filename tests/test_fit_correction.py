"""The fit's corrections of the landmark network (`handtex.fit_correction`) and the joint
definition offsets of the fit (`handtex.fit.HandFitter`): crops' world landmarks fuse back to
the hand they share, the world correction is rotation-equivariant and mirrors for left hands,
files round-trip, and offsets let the fit recover a hand whose keypoints are defined apart."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handtex.assets import load_asset
from handtex.camera import intrinsics
from handtex.fit import FitSettings, HandFitter, keypoint_bone_frames, project
from handtex.fit_correction import (
    PALM_KEYPOINTS,
    FitCorrection,
    blend_screen_depth,
    fuse_world_landmarks,
    load_fit_correction,
)
from handtex.hand_layer import axis_angle_to_matrix, forward
from handtex.mirror import mirror_points
from handtex.pose_metrics import pa_mpjpe
from handtex.pose_prior import sample_betas, sample_global_orient
from handtex.skeleton import MANO_PARENTS

K = intrinsics(12500.0, (320.0, 240.0))


@pytest.fixture(scope="module")
def asset():
    return load_asset()


@pytest.fixture(scope="module")
def hand(asset):
    """A posed hand's keypoints (21, 3), centred."""
    rng = np.random.default_rng(5)
    fitter = HandFitter(asset)
    out = forward(
        asset,
        axis_angle_to_matrix(sample_global_orient(rng)),
        fitter.prior.angles_to_rotmats(fitter.prior.sample_angles(rng)),
        sample_betas(rng, scale=0.7),
    )
    return out.keypoints - out.keypoints.mean(0)


def test_fused_crops_give_back_the_hand_they_share(hand):
    rng = np.random.default_rng(0)
    rots = Rotation.random(4, random_state=1).as_matrix()
    crops = np.stack([hand @ r.T + rng.normal(0, 0.004, (21, 3)) + 0.3 for r in rots])
    presence = np.array([0.9, 0.95, 0.99, 0.97])
    fused = fuse_world_landmarks(crops, presence)
    # In the frame of the most present crop, centred; closer to the truth than one crop.
    assert abs(fused.mean(0)).max() < 1e-12
    one = float(pa_mpjpe(crops[2][None], hand[None])[0])
    assert float(pa_mpjpe(fused[None], hand[None])[0]) < one
    # ... and turned as the most present crop sees the hand (one crop's noise: ~6.4 mm).
    assert np.linalg.norm(fused - hand @ rots[2].T, axis=1).mean() < 0.0045


def test_fusion_leaves_out_absent_crops_and_keeps_a_single_one(hand):
    junk = np.random.default_rng(2).normal(0, 0.05, (21, 3))
    fused = fuse_world_landmarks(np.stack([hand, junk, hand]), np.array([0.9, 0.01, 0.8]))
    np.testing.assert_allclose(fused, hand, atol=1e-12)
    alone = fuse_world_landmarks((hand + 1.0)[None], np.array([0.2]))
    np.testing.assert_allclose(alone, hand, atol=1e-12)


def _correction(asset, seed=3):
    rng = np.random.default_rng(seed)
    rest = forward(asset, np.eye(3), np.zeros((15, 3)), None, skin=False).keypoints
    palm = rest[list(PALM_KEYPOINTS)] - rest[list(PALM_KEYPOINTS)].mean(0)
    return FitCorrection(
        definition_offsets=rng.normal(0, 0.004, (21, 3)),
        world_matrix=rng.normal(0, 0.05, (64, 63)) * np.r_[np.ones(63), 0.01][:, None],
        palm_template=palm,
        info={"asset_sha256": asset.sha256},
    )


def test_world_correction_is_rotation_equivariant_and_mirrors_for_left_hands(asset, hand):
    corr = _correction(asset)
    fixed = corr.correct_world(hand)
    assert fixed.shape == (21, 3) and abs(fixed.mean(0)).max() < 1e-12
    assert np.abs(fixed - hand).max() > 1e-4  # it does something
    r = Rotation.from_rotvec([0.3, -1.2, 0.7]).as_matrix()
    np.testing.assert_allclose(corr.correct_world(hand @ r.T + 0.1), fixed @ r.T, atol=1e-9)
    left = corr.correct_world(mirror_points(hand), "left")
    np.testing.assert_allclose(left, mirror_points(fixed), atol=1e-9)
    # No world matrix: the landmarks, centred.
    np.testing.assert_allclose(FitCorrection().correct_world(hand + 2.0), hand, atol=1e-12)


def test_a_correction_file_round_trips_and_belongs_to_its_asset(asset, tmp_path):
    assert load_fit_correction(tmp_path).world_matrix is None  # none in the folder
    corr = _correction(asset)
    corr.save(tmp_path / "fit_correction.npz")
    back = load_fit_correction(tmp_path, asset.sha256)
    np.testing.assert_array_equal(back.world_matrix, corr.world_matrix)
    np.testing.assert_array_equal(back.definition_offsets, corr.definition_offsets)
    assert back.info == corr.info
    assert back.screen_depth is False
    with pytest.raises(ValueError, match="asset"):
        load_fit_correction(tmp_path, "another-asset")
    FitCorrection(screen_depth=True).save(tmp_path / "fit_correction.npz")
    assert load_fit_correction(tmp_path).screen_depth is True
    # A file written before the flag existed reads as the world landmarks alone.
    np.savez(tmp_path / "fit_correction.npz", world_matrix=corr.world_matrix)
    assert load_fit_correction(tmp_path).screen_depth is False


def _image_landmarks(world: np.ndarray, pixels_per_metre: float) -> np.ndarray:
    """What the landmark network's image landmarks would be for an orthographic view of
    `world` (21, 3): pixels in x, y around (300, 200), depth at the same scale."""
    return world * pixels_per_metre + np.array([300.0, 200.0, 0.0])


def test_the_screen_depth_blend_keeps_an_agreeing_depth_and_halves_a_missing_one(hand):
    lm = _image_landmarks(hand, 2500.0)
    np.testing.assert_allclose(blend_screen_depth(hand + 0.2, lm), hand, atol=1e-12)
    flat = hand * np.array([1.0, 1.0, 0.0])  # a world reading with no depth at all
    blended = blend_screen_depth(flat, lm)
    np.testing.assert_allclose(blended[:, :2], hand[:, :2], atol=1e-12)
    np.testing.assert_allclose(blended[:, 2], 0.5 * (hand[:, 2] - hand[:, 2].mean()), atol=1e-12)
    # A batch of crops: each blended with its own image landmarks.
    crops = np.stack([hand, flat])
    np.testing.assert_allclose(
        blend_screen_depth(crops, np.stack([lm, lm])), np.stack([hand, blended]), atol=1e-12
    )


def test_the_correction_blends_the_screen_depth_only_when_it_says_so(hand):
    lm = _image_landmarks(hand, 2500.0)
    flat = hand * np.array([1.0, 1.0, 0.0])
    centred = flat - flat.mean(0)
    plain, blended = FitCorrection(), FitCorrection(screen_depth=True)
    np.testing.assert_allclose(plain.fused_world(flat, lm), centred, atol=1e-12)
    np.testing.assert_allclose(blended.fused_world(flat, lm), blend_screen_depth(flat, lm))
    np.testing.assert_allclose(blended.fused_world(flat), centred, atol=1e-12)  # no landmarks
    crops, presence = np.stack([flat, flat]), np.array([0.9, 0.8])
    np.testing.assert_allclose(
        blended.fused_world(flat, crop_world=crops, crop_landmarks=np.stack([lm, lm]),
                            crop_presence=presence),
        fuse_world_landmarks(blend_screen_depth(crops, np.stack([lm, lm])), presence),
        atol=1e-12,
    )  # fmt: skip
    with pytest.raises(ValueError, match="world landmarks"):
        blended.fused_world()


def test_each_keypoint_is_carried_by_the_bone_that_ends_there():
    frames = keypoint_bone_frames(MANO_PARENTS)
    # wrist, then per finger (thumb, index, middle, ring, pinky): root joint's parent is the
    # wrist, the next two joints' parents are the chain, the tip rides on the last joint.
    expected = [0, 0, 13, 14, 15, 0, 1, 2, 3, 0, 4, 5, 6, 0, 10, 11, 12, 0, 7, 8, 9]
    assert frames.tolist() == expected


def test_offsets_let_the_fit_recover_a_hand_whose_keypoints_are_defined_apart(asset):
    rng = np.random.default_rng(11)
    offsets = rng.normal(0, 0.006, (21, 3))
    shifted = HandFitter(asset, FitSettings(max_iterations=20), definition_offsets=offsets)
    plain = HandFitter(asset, FitSettings(max_iterations=20))
    go = axis_angle_to_matrix(sample_global_orient(rng))
    hp = plain.prior.angles_to_rotmats(plain.prior.sample_angles(rng))
    out = forward(asset, go, hp, sample_betas(rng, scale=0.5))
    t = np.array([0.05, -0.02, 3.5])
    moved = shifted.moved_keypoints(out.keypoints, out.transforms) + t  # what a network sees
    world = moved - moved.mean(0)
    fit = shifted.fit(project(moved, K), K, world=world)
    base = plain.fit(project(moved, K), K, world=world)
    truth = out.keypoints + t

    def err(kp):
        return float(pa_mpjpe(kp[None], truth[None])[0])

    assert err(fit.keypoints) < 0.5 * err(base.keypoints)
    # Its 2D keypoints are the moved ones', which is what it matched.
    np.testing.assert_allclose(fit.keypoints_2d, project(fit.landmark_keypoints, K))
    assert fit.residual_box_after < base.residual_box_after
    # Zero offsets change nothing.
    zero = HandFitter(asset, FitSettings(max_iterations=20), definition_offsets=np.zeros((21, 3)))
    np.testing.assert_allclose(
        zero.fit(project(moved, K), K, world=world).keypoints, base.keypoints, atol=1e-9
    )
