"""Learning the fit's corrections (`training.keypoints.fit_correction`) on readings whose
errors are planted: the definition offsets and a shrunken world come back out."""

import numpy as np
import pytest

from handtex.assets import load_asset
from handtex.camera import intrinsics
from handtex.fit import HandFitter, project
from handtex.hand_layer import axis_angle_to_matrix, forward, matrix_to_axis_angle
from handtex.pose_metrics import pa_mpjpe
from handtex.pose_prior import sample_betas, sample_global_orient
from training.keypoints.fit_correction import READ_FIELDS, definition_offsets, learn, ridge

K = intrinsics(1500.0, (320.0, 240.0))


@pytest.fixture(scope="module")
def planted():
    """Readings of 60 right hands: 2D keypoints moved by known bone-frame offsets; world
    landmarks in 3 noisy crops, 0.85 x the truth (MediaPipe's are small against our asset)
    and each keypoint off by a fixed amount in the hand's frame (its own definitions)."""
    asset = load_asset()
    offsets = np.random.default_rng(0).normal(0, 0.005, (21, 3))
    mover = HandFitter(asset, definition_offsets=offsets)
    world_bias = np.random.default_rng(2).normal(0, 0.008, (21, 3))
    rng = np.random.default_rng(1)
    reads = {k: [] for k in READ_FIELDS}
    for _ in range(60):
        go = sample_global_orient(rng)
        angles = mover.prior.sample_angles(rng)
        hp = mover.prior.angles_to_rotmats(angles)
        betas = sample_betas(rng, scale=0.5)
        out = forward(asset, axis_angle_to_matrix(go), hp, betas, skin=False)
        t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.5, 0.8)])
        kp3d = out.keypoints + t
        moved = mover.moved_keypoints(out.keypoints, out.transforms) + t
        kp2d = project(kp3d, K)
        centred = kp3d - kp3d.mean(0)
        seen = centred + world_bias @ axis_angle_to_matrix(go).T
        crops = np.stack([0.85 * seen + rng.normal(0, 0.002, (21, 3)) for _ in range(3)])
        # The image landmarks: the truth's pixels, and its depth at the pixels' scale.
        depth_px = (kp3d[:, 2] - kp3d[:, 2].mean()) * K[0, 0] / kp3d[:, 2].mean()
        image_lm = np.c_[kp2d, depth_px]
        crop_lm = np.stack([image_lm + rng.normal(0, 0.5, (21, 3)) for _ in range(3)])
        values = {
            "keypoints_2d": kp2d,
            "keypoints_3d": kp3d,
            "intrinsics": K,
            "box": np.r_[kp2d.min(0), kp2d.max(0)],
            "right": True,
            "global_orient": go,
            "hand_pose": matrix_to_axis_angle(hp).reshape(45),
            "betas": betas,
            "lm_keypoints": project(moved, K),
            "crop_world": crops,
            "crop_presence": np.array([0.9, 0.95, 0.99]),
            "presence": 0.99,
            "lm_right": True,
            "crop_landmarks": crop_lm,
        }
        for k in READ_FIELDS:
            reads[k].append(np.asarray(values[k]))
    return asset, offsets, {k: np.stack(v) for k, v in reads.items()}


def test_planted_definition_offsets_are_recovered(planted):
    asset, offsets, reads = planted
    found, used = definition_offsets(reads, asset)
    assert used >= 50  # the well-read ones (a few planted offsets exceed 0.1 of a box)
    # Depth is seen only through perspective, so the check is on the image-plane motion.
    assert np.abs(found - offsets).mean() < 0.3 * np.abs(offsets).mean()


def test_the_learned_world_correction_undoes_a_shrunken_biased_world(planted):
    asset, _, reads = planted
    correction, figures = learn(reads, asset, validation=0.25)
    assert (
        figures["validation_pa_mpjpe_mm_by_ridge"][str(figures["ridge"])]
        < (figures["validation_pa_mpjpe_mm_fused"])
    )
    # The corrected world has the truth's size (PA-MPJPE ignores size; the fit does not).
    assert correction.screen_depth  # the default: the image landmarks' depth blended in
    fused = correction.fused_world(
        crop_world=reads["crop_world"][0],
        crop_landmarks=reads["crop_landmarks"][0],
        crop_presence=reads["crop_presence"][0],
    )
    fixed = correction.correct_world(fused)
    truth = reads["keypoints_3d"][0] - reads["keypoints_3d"][0].mean(0)
    size = np.linalg.norm(fixed, axis=1).mean() / np.linalg.norm(truth, axis=1).mean()
    assert size == pytest.approx(1.0, abs=0.03)
    assert float(pa_mpjpe(fixed[None], truth[None])[0]) < 0.004


def test_ridge_recovers_an_affine_map():
    rng = np.random.default_rng(3)
    x = rng.normal(0, 0.05, (400, 63))
    a = rng.normal(0, 0.1, (64, 63))
    y = x + np.c_[x, np.ones(400)] @ a
    np.testing.assert_allclose(ridge(x, y, 1e-12), a, atol=1e-6)


def test_the_command_reads_renders_of_the_preset_it_names_and_records_it(
    planted, tmp_path, monkeypatch
):
    import training.keypoints.fit_correction as fc
    from handtex.fit_correction import FitCorrection

    _, _, reads = planted
    asked = {}

    def fake_read(seed, count, model_dir, synth_config=None):
        asked.update(seed=seed, count=count, config=synth_config)
        return reads

    monkeypatch.setattr(fc, "read_renders", fake_read)
    out = tmp_path / "fit_correction.npz"
    argv = ["--count", "60", "--seed", "5", "--output", str(out)]
    assert (
        fc.main([*argv, "--preset", "+straight_fingers", "--cache", str(tmp_path / "r.npz")]) == 0
    )
    from training.synth.presets import preset

    assert asked == {"seed": 5, "count": 60, "config": preset("+straight_fingers", count=60)}
    info = FitCorrection.load(out).info
    cache = tmp_path / "r.npz"
    assert info["command"] == (  # every option given, so the command reproduces the file
        f"python -m training.keypoints.fit_correction --count 60 --seed 5 "
        f"--preset +straight_fingers --cache {cache} --output {out}"
    )
    assert "+straight_fingers configuration" in info["data"]


def test_an_unknown_preset_is_refused_before_any_render(tmp_path, monkeypatch, capsys):
    import training.keypoints.fit_correction as fc

    monkeypatch.setattr(fc, "read_renders", lambda *a, **k: pytest.fail("rendered"))
    with pytest.raises(SystemExit) as err:
        fc.main(["--preset", "+nope", "--output", str(tmp_path / "x.npz")])
    assert err.value.code == 2
    assert "+straight_fingers" in capsys.readouterr().err
