"""Real-data loaders (HaMeR shards, HaMeR eval npz, FreiHAND) on tiny fixtures they write.

Pins: each loader yields the HandSample contract; a marker drawn at a keypoint in
the full image lands on that keypoint in the crop; left hands are mirrored; pickles
that name code are refused with the sample named; missing files/keys say what and where.
"""

from __future__ import annotations

import json
import os
import pickle

import numpy as np
import pytest
from _dataset_fixtures import (
    EVAL_ROWS,
    MARKED,
    Reduces,
    check_hand_sample,
    hamer_hand,
    jpeg_bytes,
    marker_centroid,
    marker_image,
    write_eval_npz,
    write_freihand,
    write_hamer_shard,
    write_tar,
)

from handtex.assets.safe_pickle import UnsafePickleError
from handtex.camera import CROP_SIZE
from handtex.mirror import mirror_axis_angle
from training.data.crop import (
    box_from_center_scale,
    box_from_keypoints,
    crop_hand_sample,
    expand_to_aspect,
)
from training.data.freihand import FreiHandDataset
from training.data.hamer_eval import HamerEvalDataset, load_npz
from training.data.hamer_shards import (
    HamerShards,
    ShardFormatError,
    expand_braces,
    expand_shard_urls,
)
from training.data.sample import HandSample

TOL_PX = 1.5


def _assert_marker_at_keypoint(sample: HandSample) -> None:
    target = sample.keypoints_2d[MARKED, :2]
    found = marker_centroid(sample.image, target)
    assert found is not None, f"{sample.name}: no marker near {target}"
    assert np.linalg.norm(found - target) < TOL_PX, f"{sample.name}: {found} vs {target}"


# --- the shared crop ------------------------------------------------------------------


def test_crop_marker_lands_on_keypoint_and_mirrors():
    marker = (171.5, 101.5)
    image = marker_image(320, 240, marker)
    kp = np.zeros((21, 3))
    kp[MARKED] = [*marker, 1.0]
    pose = np.arange(45, dtype=np.float32) / 45
    args = dict(keypoints_2d=kp, keypoints_3d=np.ones((21, 3)), hand_pose=pose, name="t")
    right = crop_hand_sample(image, (150.0, 120.0), 120.0, True, **args)
    left = crop_hand_sample(image, (150.0, 120.0), 120.0, False, **args)
    _assert_marker_at_keypoint(right)
    _assert_marker_at_keypoint(left)
    x_r, x_l = right.keypoints_2d[MARKED, 0], left.keypoints_2d[MARKED, 0]
    assert x_r + x_l == pytest.approx(CROP_SIZE)  # mirrored about the crop centre
    assert marker_centroid(left.image, right.keypoints_2d[MARKED, :2]) is None
    assert np.abs(left.image.astype(int) - right.image[:, ::-1].astype(int)).mean() < 1.0
    np.testing.assert_allclose(left.keypoints_3d[:, 0], -1.0)
    np.testing.assert_allclose(left.hand_pose, mirror_axis_angle(pose.reshape(15, 3)).reshape(-1))
    # only the annotated keypoint is visible; the rest have zero confidence
    assert right.keypoint_visible.sum() == 1 and right.keypoint_visible[MARKED]


def test_box_helpers_follow_hamer():
    # 200 * (0.5, 0.6) = (100, 120): grown to 192:256 -> h = 133.3, side = max
    _, side = box_from_center_scale((0, 0), (0.5, 0.6), rescale=1.0, aspect_wh=(192, 256))
    assert side == pytest.approx(100 * 256 / 192)
    _, side = box_from_center_scale((0, 0), 0.3, rescale=2.0)
    assert side == pytest.approx(120.0)
    np.testing.assert_allclose(expand_to_aspect(np.array([30.0, 80.0]), (192, 256)), [60.0, 80.0])
    kp = np.array([[10, 20, 1.0], [50, 100, 1.0], [500, 500, 0.0]] + [[30, 30, 1.0]] * 18)
    centre, side = box_from_keypoints(kp)  # the zero-confidence point is ignored
    np.testing.assert_allclose(centre, [30.0, 60.0])
    assert side == pytest.approx(160.0)


def test_crop_full_image_extras_for_the_synthetic_engine():
    mask = np.zeros((100, 100), bool)
    mask[40:60, 50:70] = True  # x in [50, 70): right of the crop centre (50)
    extras = dict(hand_mask=mask, vertices=np.ones((5, 3)), cam_t=np.array([0.1, 0.2, 3.0]))
    image = np.zeros((100, 100, 3), np.uint8)
    right = crop_hand_sample(image, (50, 50), 100.0, True, **extras, name="r")
    left = crop_hand_sample(image, (50, 50), 100.0, False, **extras, name="l")
    check_hand_sample(right)
    check_hand_sample(left)
    assert right.hand_mask[102:154, 130:178].all() and right.hand_mask[:, :128].sum() == 0
    np.testing.assert_array_equal(left.hand_mask, right.hand_mask[:, ::-1])
    np.testing.assert_allclose(left.vertices[:, 0], -1.0)
    np.testing.assert_allclose(left.cam_t, [-0.1, 0.2, 3.0], rtol=1e-6)
    assert right.keypoint_visible.sum() == 0  # no keypoints given: none visible


@pytest.mark.parametrize("right", [True, False])
def test_crop_intrinsics_project_stored_3d_onto_crop_keypoints(right):
    k = np.array([[500.0, 0.0, 160.0], [0.0, 480.0, 120.0], [0.0, 0.0, 1.0]])
    xyz = np.random.default_rng(0).normal([0.02, -0.01, 0.5], 0.03, (21, 3))
    kp = np.ones((21, 3))
    kp[:, :2] = _project(xyz, k)
    image = np.zeros((240, 320, 3), np.uint8)
    sample = crop_hand_sample(image, (170, 110), 150.0, right, kp, keypoints_3d=xyz, intrinsics=k)
    projected = _project(sample.keypoints_3d[:, :3], sample.intrinsics)
    np.testing.assert_allclose(projected, sample.keypoints_2d[:, :2], atol=1e-3)


def _project(xyz: np.ndarray, k: np.ndarray) -> np.ndarray:
    uvw = np.asarray(xyz, np.float64) @ np.asarray(k, np.float64).T
    return uvw[:, :2] / uvw[:, 2:]


def test_crop_keypoints_outside_the_image_are_not_visible():
    kp = np.ones((21, 3))
    kp[:, :2] = 50.0
    kp[0, :2] = [-5.0, 50.0]
    sample = crop_hand_sample(np.zeros((100, 100, 3), np.uint8), (50, 50), 200.0, True, kp)
    assert not sample.keypoint_visible[0] and sample.keypoint_visible[1:].all()


# --- HaMeR webdataset shards -------------------------------------------------------------


def test_shards_yield_samples_with_markers_on_keypoints(tmp_path):
    path, hands = write_hamer_shard(tmp_path / "shard-000000.tar")
    samples = list(HamerShards(path))
    assert len(samples) == 3  # the second image holds two hands
    for sample, hand in zip(samples, hands, strict=True):
        check_hand_sample(sample)
        _assert_marker_at_keypoint(sample)
        assert sample.right == bool(hand["right"])
        assert sample.has_pose
        np.testing.assert_allclose(sample.box_center, hand["center"])
    assert [s.name for s in samples] == [
        "shard-000000/img_000/0",
        "shard-000000/img_001/0",
        "shard-000000/img_001/1",
    ]


def test_shard_left_hand_is_mirrored(tmp_path):
    path, hands = write_hamer_shard(tmp_path / "s.tar")
    left = list(HamerShards(path))[2]
    hand = hands[2]
    assert not left.right
    unmirrored = crop_hand_sample(
        np.zeros((240, 320, 3), np.uint8),
        left.box_center,
        left.box_size,
        True,
        hand["keypoints_2d"],
    )
    x = unmirrored.keypoints_2d[MARKED, 0]
    assert left.keypoints_2d[MARKED, 0] == pytest.approx(CROP_SIZE - x, abs=1e-4)
    assert marker_centroid(left.image, unmirrored.keypoints_2d[MARKED, :2]) is None
    np.testing.assert_allclose(left.keypoints_3d[:, 0], -hand["keypoints_3d"][:, 0], rtol=1e-6)
    np.testing.assert_allclose(left.global_orient, hand["hand_pose"][:3] * [1, -1, -1], rtol=1e-6)


def test_shard_box_is_hamer_scale_grown_to_vit_aspect(tmp_path):
    path, _ = write_hamer_shard(tmp_path / "s.tar")
    first = next(iter(HamerShards(path)))
    assert first.box_size == pytest.approx(200 * 0.5 * 256 / 192, rel=1e-6)
    assert next(iter(HamerShards(path, aspect_wh=None))).box_size == pytest.approx(120.0)


def test_shard_patterns_braces_globs_lists(tmp_path):
    for i in range(3):
        write_hamer_shard(tmp_path / f"shard-{i:06d}.tar")
    brace = str(tmp_path / "shard-{000000..000002}.tar")
    assert [p.name for p in expand_shard_urls(brace)] == [f"shard-{i:06d}.tar" for i in range(3)]
    assert len(expand_shard_urls(str(tmp_path / "shard-*.tar"))) == 3
    assert expand_braces("a{1..3}b{x,y}") == ["a1bx", "a1by", "a2bx", "a2by", "a3bx", "a3by"]
    dataset = HamerShards([tmp_path / "shard-000000.tar", str(tmp_path / "shard-00000[12].tar")])
    assert sum(1 for _ in dataset) == 9
    with pytest.raises(FileNotFoundError, match="shard-000003.tar"):
        expand_shard_urls(str(tmp_path / "shard-{000000..000003}.tar"))
    with pytest.raises(FileNotFoundError, match="no shard matches"):
        HamerShards(str(tmp_path / "nothing-*.tar"))


def test_shards_are_read_lazily(tmp_path):
    path, _ = write_hamer_shard(tmp_path / "s.tar")
    members = [
        ("a.jpg", jpeg_bytes(marker_image(64, 64, (30.5, 30.5)))),
        ("a.data.pyd", pickle.dumps([hamer_hand((30.5, 30.5), (32, 32), 0.2)])),
        ("b.jpg", b"not read yet"),
    ]
    bad = write_tar(tmp_path / "bad.tar", members)
    it = iter(HamerShards([path, bad]))
    assert len([next(it) for _ in range(4)]) == 4  # the broken sample b is not touched yet
    with pytest.raises(ShardFormatError, match=r"sample 'b' has no b\.data\.pyd"):
        next(it)


def test_malicious_data_pyd_is_refused_naming_the_sample(tmp_path):
    marker = tmp_path / "pwned"
    payload = [{"center": np.zeros(2), "scale": Reduces(os.makedirs, str(marker))}]
    members = [
        ("good.jpg", jpeg_bytes(marker_image(64, 64, (30.5, 30.5)))),
        ("good.data.pyd", pickle.dumps([hamer_hand((30.5, 30.5), (32, 32), 0.2)])),
        ("evil_017.jpg", jpeg_bytes(marker_image(64, 64, (30.5, 30.5)))),
        ("evil_017.data.pyd", pickle.dumps(payload)),
    ]
    path = write_tar(tmp_path / "shard.tar", members)
    with pytest.raises(UnsafePickleError, match=r"shard\.tar: sample 'evil_017'.*os\.makedirs"):
        list(HamerShards(path))
    assert not marker.exists()


def test_shard_missing_key_is_named(tmp_path):
    hand = hamer_hand((30.5, 30.5), (32, 32), 0.2)
    del hand["scale"]
    members = [
        ("k1.jpg", jpeg_bytes(marker_image(64, 64, (30.5, 30.5)))),
        ("k1.data.pyd", pickle.dumps([hand])),
    ]
    path = write_tar(tmp_path / "s.tar", members)
    with pytest.raises(ShardFormatError, match=r"sample 'k1' hand 0: data.pyd lacks \['scale'\]"):
        list(HamerShards(path))
    path = write_tar(tmp_path / "t.tar", [("k2.data.pyd", pickle.dumps([hand]))])
    with pytest.raises(ShardFormatError, match=r"sample 'k2' has no k2\.jpg"):
        list(HamerShards(path))


# --- HaMeR evaluation npz ----------------------------------------------------------------


def test_eval_npz_yields_samples(tmp_path):
    npz, images = write_eval_npz(tmp_path)
    dataset = HamerEvalDataset(npz, images)
    assert len(dataset) == len(EVAL_ROWS)
    for i, row in enumerate(EVAL_ROWS):
        sample = dataset[i]
        check_hand_sample(sample)
        _assert_marker_at_keypoint(sample)
        assert sample.right == row[5]
        assert sample.box_size == pytest.approx(2.0 * 200 * row[4])  # HaMeR: rescale 2
        assert not sample.has_pose and sample.keypoints_3d.sum() == 0
    left = dataset[1]
    assert not left.keypoint_visible[3]  # conf 0 -> not visible
    assert left.keypoint_visible.sum() == 20
    unmirrored = crop_hand_sample(
        np.zeros((200, 300, 3), np.uint8),
        left.box_center,
        left.box_size,
        True,
        dataset.keypoints_2d[1],
    )
    assert left.keypoints_2d[MARKED, 0] == pytest.approx(
        CROP_SIZE - unmirrored.keypoints_2d[MARKED, 0]
    )
    assert dataset.info(0) == {
        "imgname": EVAL_ROWS[0][0],
        "personid": 0,
        "extra_info": {"seq": "seq_a"},
    }


def test_eval_npz_explicit_visibility_and_mano(tmp_path):
    vis = np.ones((2, 21), bool)
    vis[0, MARKED] = False
    pose = np.random.default_rng(0).normal(0, 0.3, (2, 48)).astype(np.float32)
    extra = {
        "keypoint_visible": vis,
        "hand_pose": pose,
        "has_hand_pose": np.array([1.0, 0.0]),
        "betas": np.ones((2, 10)),
        "has_betas": np.ones(2),
        "hand_keypoints_3d": np.ones((2, 21, 4)),
    }
    npz, images = write_eval_npz(tmp_path, extra=extra)
    dataset = HamerEvalDataset(npz, images)
    first, second = dataset[0], dataset[1]
    assert not first.keypoint_visible[MARKED] and first.keypoint_visible.sum() == 20
    assert first.has_pose and not second.has_pose
    assert first.has_betas and second.has_betas
    np.testing.assert_allclose(first.hand_pose, pose[0, 3:])
    np.testing.assert_allclose(second.keypoints_3d[:, 0], -1.0)  # left: x mirrored
    np.testing.assert_allclose(second.betas, 1.0)


def test_eval_npz_object_arrays_go_through_the_safe_unpickler(tmp_path):
    marker = tmp_path / "pwned"
    evil = np.array([Reduces(os.makedirs, str(marker)), None], dtype=object)
    npz, images = write_eval_npz(tmp_path, extra={"extra_info": evil})
    with pytest.raises(UnsafePickleError, match=r"extra_info.*os\.makedirs"):
        HamerEvalDataset(npz, images)
    assert not marker.exists()
    npz, _ = write_eval_npz(tmp_path)
    assert load_npz(npz)["extra_info"][1] == {"seq": "seq_b"}


def test_eval_npz_missing_things_are_named(tmp_path):
    npz, images = write_eval_npz(tmp_path, drop=("center",))
    with pytest.raises(KeyError, match=r"TEST_fixture_img_all.npz lacks \['center'\]"):
        HamerEvalDataset(npz, images)
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        HamerEvalDataset(tmp_path / "nope.npz", images)
    npz, images = write_eval_npz(tmp_path)
    (images / EVAL_ROWS[1][0]).unlink()
    dataset = HamerEvalDataset(npz, images)
    with pytest.raises(FileNotFoundError, match=r"seq_b/000007.jpg \(imgname\[1\] of .*\.npz\)"):
        dataset[1]
    with pytest.raises(FileNotFoundError, match="image root"):
        HamerEvalDataset(npz, tmp_path / "no_images")


# --- FreiHAND ------------------------------------------------------------------------------


def test_freihand_yields_samples_from_projected_joints(tmp_path):
    root = write_freihand(tmp_path)
    dataset = FreiHandDataset(root, versions=("gs", "hom"), with_vertices=True)
    assert len(dataset) == 4 and dataset.num_hands == 2
    assert [dataset.image_path(i).name for i in range(4)] == [f"{i:08d}.jpg" for i in range(4)]
    xyz = json.loads((root / "training_xyz.json").read_text())
    mano = json.loads((root / "training_mano.json").read_text())
    for i in range(4):
        sample = dataset[i]
        check_hand_sample(sample)
        _assert_marker_at_keypoint(sample)
        hand = i % 2
        assert sample.right and sample.has_pose
        assert sample.vertices.shape == (778, 3)
        np.testing.assert_allclose(sample.keypoints_3d[:, :3], xyz[hand], rtol=1e-6)
        np.testing.assert_allclose(sample.betas, mano[hand][0][48:58], rtol=1e-6)
        assert sample.keypoint_visible.all()
        projected = _project(sample.keypoints_3d[:, :3], sample.intrinsics)
        np.testing.assert_allclose(projected, sample.keypoints_2d[:, :2], atol=1e-3)
    assert dataset[0].name == "freihand/training/00000000"
    assert dataset[3].name == "freihand/training/00000003"
    np.testing.assert_allclose(dataset[0].image_size, [224, 224])


def test_freihand_missing_things_are_named(tmp_path):
    root = write_freihand(tmp_path / "a", skip=("training_xyz.json",))
    with pytest.raises(FileNotFoundError, match=r"joints file .*training_xyz\.json"):
        FreiHandDataset(root)
    root = write_freihand(tmp_path / "b", versions=1)
    with pytest.raises(FileNotFoundError, match=r"00000002\.jpg \(sample 2\)"):
        FreiHandDataset(root, versions=("gs", "hom"))[2]
    with pytest.raises(ValueError, match="only the 'gs' version"):
        FreiHandDataset(root, split="evaluation", versions=("hom",))
    root = write_freihand(tmp_path / "c", skip=("training_mano.json",))
    assert not FreiHandDataset(root)[0].has_pose


# --- one structure for every source -------------------------------------------------------

REQUIRED_FIELDS = {
    "image",
    "keypoints_2d",
    "keypoints_3d",
    "keypoint_visible",
    "box_center",
    "box_size",
    "image_size",
    "right",
    "global_orient",
    "hand_pose",
    "betas",
    "has_pose",
    "has_betas",
    "name",
}


def _signature(sample: HandSample) -> dict[str, tuple]:
    """Field -> (dtype, ndim) of what the sample carries (optional fields may be absent)."""
    return {
        name: ("str",) if name == "name" else (value.dtype.str, value.ndim)
        for name, value in sample.arrays().items()
    }


def _assert_same_structure(samples: list[HandSample]) -> None:
    signatures = [_signature(s) for s in samples]
    for sample, sig in zip(samples, signatures, strict=True):
        check_hand_sample(sample)
        assert REQUIRED_FIELDS <= sig.keys(), f"{sample.name} lacks {REQUIRED_FIELDS - sig.keys()}"
        for name in sig:
            others = {
                s.name: g[name] for s, g in zip(samples, signatures, strict=True) if name in g
            }
            assert len(set(others.values())) == 1, f"{name} differs: {others}"
        back = HandSample.from_arrays(sample.arrays())
        for name, value in sample.arrays().items():
            np.testing.assert_array_equal(getattr(back, name), value)


def _loader_samples(tmp_path) -> list[HandSample]:
    shard, _ = write_hamer_shard(tmp_path / "s.tar")
    npz, images = write_eval_npz(tmp_path)
    fh = FreiHandDataset(write_freihand(tmp_path / "fh"), with_vertices=True)
    return [next(iter(HamerShards(shard))), HamerEvalDataset(npz, images)[1], fh[0]]


def test_all_loaders_yield_the_same_structure(tmp_path):
    _assert_same_structure(_loader_samples(tmp_path))


def test_loaders_match_the_synthetic_structure(tmp_path):
    engine = pytest.importorskip("training.synth.engine")
    synthetic = engine.SyntheticHands(engine.SynthConfig(count=1), seed=0)[0]
    _assert_same_structure([synthetic, *_loader_samples(tmp_path)])
