"""The engine's realism steps: presets, camera placements, the forearm, lighting, camera
effects and photo-like backgrounds (bench realism measures them; these pin what they do)."""

import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from training.synth.background import BackgroundSource, photo_like
from training.synth.camera_effects import CameraEffects, apply_camera, gaussian_blur, motion_blur
from training.synth.engine import SynthConfig, SyntheticHands
from training.synth.forearm import Forearm
from training.synth.lighting import shadow_mask
from training.synth.presets import ABLATION, PRESETS, preset
from training.synth.views import VIEW_COS_RANGE, photo_view, view_rotation


@pytest.fixture(scope="module")
def realistic():
    return SyntheticHands(preset(ABLATION[-1], count=20), seed=11)


def same_bytes(a, b) -> bool:
    aa, bb = a.arrays(), b.arrays()
    return aa.keys() == bb.keys() and all(
        np.asarray(aa[k]).tobytes() == np.asarray(bb[k]).tobytes() for k in aa
    )


def test_presets_add_one_step_each_and_end_at_the_default():
    assert ABLATION[0] == "baseline"
    base = preset("baseline")
    assert not base.forearm and not base.seam_fill and base.lighting is None
    assert base.camera is None and base.view == "uniform"
    for before, after in zip(ABLATION, ABLATION[1:], strict=False):
        changed = {k for k in PRESETS[after] if PRESETS[after][k] != PRESETS[before].get(k)}
        assert changed, f"{after} changes nothing over {before}"
    assert preset(ABLATION[-1]) == SynthConfig()
    with pytest.raises(KeyError, match="unknown engine preset") as err:
        preset("nope")
    assert str(err.value).startswith("unknown engine preset 'nope'; known: ")  # not repr-quoted


def test_realistic_samples_are_deterministic_per_seed_and_index(realistic):
    again = SyntheticHands(preset(ABLATION[-1], count=20), seed=11)
    assert same_bytes(realistic[3], again[3])
    assert not np.array_equal(realistic[3].image, realistic[4].image)
    a, b = realistic.full_image(2), again.full_image(2)
    assert a.image.tobytes() == b.image.tobytes()


def test_the_forearm_changes_pixels_but_not_the_labels():
    cfg = preset("+views", count=6)
    plain = SyntheticHands(cfg, seed=3)
    arm = SyntheticHands(dataclasses.replace(cfg, forearm=True), seed=3)
    changed = 0
    for i in range(6):
        a, b = plain[i], arm[i]
        np.testing.assert_array_equal(a.keypoints_2d, b.keypoints_2d)
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.texture, b.texture)
        changed += int(not np.array_equal(a.image, b.image))
    assert changed >= 5


def test_forearm_pixels_are_not_hand_pixels():
    ds = SyntheticHands(preset("+forearm", count=8), seed=5)
    arm_pixels = 0
    for i in range(8):
        sc = ds._draw_scene(ds.rng(i))
        s = ds.config.crop_size
        from handtex.camera import crop_matrix

        k = np.vstack([crop_matrix(sc.centre, sc.side, s), [0.0, 0.0, 1.0]]) @ sc.k_full
        _, _, frags = ds.render(ds.rng(i), sc.vertices, sc.texture, k, (s, s), sc.arm)
        arm = (frags.face_id[0] >= ds.num_hand_faces).numpy()
        assert not (ds.hand_pixels(frags)[0].numpy() & arm).any()
        arm_pixels += int(arm.sum())
    assert arm_pixels > 500


def test_the_forearm_is_glued_to_the_posed_wrist_ring():
    ds = SyntheticHands(preset("+forearm", count=4), seed=2)
    fa = ds.forearm
    assert int(fa.faces.max()) < ds.asset.num_vertices + len(fa.vertices)
    assert int(fa.seam.max()) < ds.asset.num_vertices
    sc = ds._draw_scene(ds.rng(1))
    hand, arm = sc.vertices[0], sc.arm[0][0]
    # Own vertices next to the ring keep their distance to it when posed (up to the hand's
    # size and the first bit of the wrist bend): the arm moves with the hand's ring.
    near = torch.as_tensor(fa.axial < 0.015)
    rest = torch.cdist(fa.vertices[near], torch.as_tensor(ds.asset.vertices)[fa.seam]).min(1)
    posed = torch.cdist(arm[near], hand[fa.seam]).min(1).values
    assert near.sum() > 5
    assert float((posed - rest.values).abs().max()) < 0.004 + 0.15 * float(rest.values.max())


def test_committed_forearm_is_wound_outwards_and_has_provenance():
    from handtex.assets import load_asset

    asset = load_asset()
    fa = Forearm.load(asset)
    allv = np.concatenate([asset.vertices, fa.vertices.numpy()])
    tri = allv[fa.faces.numpy()]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    axis = fa.axis
    centre = tri.mean(1)
    out = centre - (centre @ axis)[:, None] * axis
    assert ((normal * out).sum(1) > 0).mean() > 0.99
    assert "CC0" in fa.provenance and "anny" in fa.provenance
    assert 0.2 < fa.length < 0.35  # metres of arm: wrist to about the elbow


def test_photo_views_never_look_from_the_wrist_cut():
    rng = np.random.default_rng(0)
    for _ in range(300):
        r = Rotation.from_rotvec(photo_view(rng, egocentric_prob=0.0)).as_matrix()
        to_camera = r.T @ np.array([0.0, 0.0, -1.0])  # hand frame
        assert VIEW_COS_RANGE[0] - 1e-9 <= to_camera[0] <= VIEW_COS_RANGE[1] + 1e-9


def test_view_rotation_puts_the_fingers_up_and_the_chosen_side_to_the_camera():
    r = view_rotation(np.array([0.0, 1.0, 0.0]), roll=0.0)  # palm to the camera
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], atol=1e-12)  # fingers up
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    turned = view_rotation(np.array([0.0, 1.0, 0.0]), roll=np.pi / 2)  # clockwise on screen
    np.testing.assert_allclose(turned @ [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], atol=1e-12)


def test_shadow_map_shadows_what_is_behind_an_occluder():
    # A small square 5 cm in front of a big one (camera frame), light from the camera.
    quad = lambda half, z: [[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]]  # noqa: E731
    verts = torch.tensor([quad(0.02, 0.45) + quad(0.2, 0.5)], dtype=torch.float32)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    pts = torch.tensor([[[0.0, 0.0, 0.5], [0.15, 0.15, 0.5], [0.0, 0.0, 0.45]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    shadow = shadow_mask(verts, faces, pts, mask, np.array([0.0, 0.0, -1.0]))
    assert shadow.tolist() == [[1.0, 0.0, 0.0]]  # under the square; beside it; the square


def test_camera_effects_blur_by_full_photo_pixels_and_stay_deterministic():
    img = np.zeros((33, 33, 3), np.float32)
    img[16, 16] = 1.0
    wide = gaussian_blur(img, 2.0)
    assert wide[16, 16, 0] < gaussian_blur(img, 1.0)[16, 16, 0] < 1.0
    streak = motion_blur(img, 7.0, 0.0)
    assert streak[16, 13:20, 0].min() > 0 and streak[10, 16, 0] == 0  # horizontal only
    assert streak.sum() == pytest.approx(img.sum(), rel=1e-3)
    photo = np.random.default_rng(0).random((64, 64, 3)).astype(np.float32)
    a = apply_camera(np.random.default_rng(5), photo, 1.0, CameraEffects())
    b = apply_camera(np.random.default_rng(5), photo, 1.0, CameraEffects())
    assert a.dtype == np.uint8 and a.tobytes() == b.tobytes()
    assert not np.array_equal(a, (photo * 255).round().astype(np.uint8))


def test_photo_like_backgrounds_are_images_and_replace_the_abstract_kinds():
    bg = photo_like(np.random.default_rng(3), 96)
    assert bg.shape == (96, 96, 3) and bg.dtype == np.float32 and 0 <= bg.min() <= bg.max() <= 1
    assert np.array_equal(bg, photo_like(np.random.default_rng(3), 96))
    kinds = {
        BackgroundSource(photo_like_prob=1.0).sample(np.random.default_rng(i), 32)[1]
        for i in range(5)
    }
    assert kinds == {"photo_like"}


def test_generation_takes_a_preset_by_name():
    from training.synth.generate import iter_samples

    first = next(iter_samples(4, 2, preset_name="baseline", desc="test"))
    want = SyntheticHands(preset("baseline", count=2), seed=4)[0]
    assert same_bytes(first, want)
    default = next(iter_samples(4, 2, desc="test"))
    assert not np.array_equal(default.image, first.image)  # the default is not the baseline


def test_an_unknown_pose_neutral_is_refused_when_the_config_is_made():
    """A config names the key and the choices before any engine is built (also the keypoint
    stage's data config)."""
    from training.config import from_dict
    from training.stages.keypoints import DataConfig

    with pytest.raises(ValueError, match=r"pose_neutral: expected one of \('rest', 'straight'\)"):
        SynthConfig(pose_neutral="flat")
    with pytest.raises(ValueError, match="pose_neutral.*'bent'"):
        from_dict(DataConfig, {"pose_neutral": "bent"})
    assert preset("+straight_fingers").pose_neutral == "straight"
