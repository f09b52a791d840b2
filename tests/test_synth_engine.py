"""The synthetic engine: determinism, keypoint visibility, occluders, shards, the CLI."""

import subprocess
import sys

import numpy as np
import pytest

from training.data.shards import ShardReader
from training.synth.engine import SynthConfig, SyntheticHands
from training.synth.occluders import Occluder


@pytest.fixture(scope="module")
def engine():
    return SyntheticHands(SynthConfig(count=50), seed=7)


def same_sample(a, b) -> bool:
    aa, bb = a.arrays(), b.arrays()
    return aa.keys() == bb.keys() and all(
        np.asarray(aa[k]).tobytes() == np.asarray(bb[k]).tobytes() for k in aa
    )


def test_same_seed_and_index_give_identical_bytes(engine):
    again = SyntheticHands(SynthConfig(count=50), seed=7)
    assert same_sample(engine[5], again[5])
    assert not same_sample(engine[5], engine[6])
    other_seed = SyntheticHands(SynthConfig(count=50), seed=8)
    assert not np.array_equal(engine[5].image, other_seed[5].image)


def test_sample_structure(engine):
    s = engine[0]
    assert s.image.shape == (256, 256, 3) and s.image.dtype == np.uint8
    assert s.vertices.shape == (engine.asset.num_vertices, 3)
    assert s.texture.shape == (224, 224, 3) and s.texture_mask.dtype == bool
    assert s.hand_mask.shape == (256, 256) and s.hand_mask.any()
    assert s.has_pose and s.has_betas and s.right
    # 3D keypoints project through the crop intrinsics onto the 2D keypoints.
    p = s.keypoints_3d[:, :3] @ s.intrinsics.T
    np.testing.assert_allclose(p[:, :2] / p[:, 2:], s.keypoints_2d[:, :2], atol=1e-2)


def test_visible_keypoints_lie_on_hand_pixels(engine):
    hits = total = 0
    for i in range(12):
        s = engine[i]
        px = np.floor(s.keypoints_2d[s.keypoint_visible, :2]).astype(int)
        hits += s.hand_mask[px[:, 1], px[:, 0]].sum()
        total += len(px)
    assert total > 50
    assert hits == total


def test_an_occluder_over_a_keypoint_flips_it_to_occluded(engine):
    index = next(i for i in range(50) if engine.generate(i, occluders=[]).keypoint_visible[0])
    clear = engine.generate(index, occluders=[])
    x, y = np.floor(clear.keypoints_2d[0, :2]).astype(int)
    mask = np.zeros((256, 256), bool)
    mask[max(y - 6, 0) : y + 7, max(x - 6, 0) : x + 7] = True
    rgb = np.zeros((256, 256, 3), np.float32)
    covered = engine.generate(index, occluders=[Occluder(mask, rgb, "box")])
    assert clear.keypoint_visible[0] and not covered.keypoint_visible[0]
    assert not covered.hand_mask[y, x]
    # The camera's blur, noise and JPEG come after the occluder: near-black, not exactly 0.
    assert covered.image[y, x].max() < 40


def test_occlusion_rate_is_in_a_sensible_range(engine):
    vis = np.mean([engine[i].keypoint_visible.mean() for i in range(20)])
    assert 0.35 < vis < 0.9


def test_cli_bytes_do_not_depend_on_worker_count(tmp_path):
    outs = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        cmd = [
            sys.executable,
            "-m",
            "training.synth",
            "--out",
            str(out),
            "--count",
            "6",
            "--seed",
            "3",
            "--workers",
            str(workers),
            "--per-shard",
            "4",
        ]
        subprocess.run(cmd, check=True, capture_output=True)
        outs.append(sorted(out.glob("*.tar")))
    assert [p.name for p in outs[0]] == ["shard-000000.tar", "shard-000001.tar"]
    for a, b in zip(*outs, strict=True):
        assert a.read_bytes() == b.read_bytes()
    # What was written reads back as the samples the engine makes in this process.
    reader = ShardReader(tmp_path / "w1")
    assert len(reader) == 6
    assert same_sample(reader[4], SyntheticHands(SynthConfig(count=6), seed=3)[4])


def test_full_image_variant_matches_the_crop_sample(engine):
    """The full image shows the same hand: its keypoints, taken into the crop, are the
    crop sample's keypoints, and its bbox holds them."""
    from handtex.camera import apply_affine, crop_matrix

    full = engine.full_image(2)
    crop = engine[2]
    h, w = full.image.shape[:2]
    assert (w, h) == tuple(crop.image_size.astype(int))
    m = crop_matrix(full.crop_center, full.crop_size)
    np.testing.assert_allclose(
        apply_affine(m, full.keypoints_2d), crop.keypoints_2d[:, :2], atol=1e-2
    )
    x1, y1, x2, y2 = full.bbox
    assert (full.keypoints_2d >= [x1, y1]).all() and (full.keypoints_2d <= [x2, y2]).all()
    np.testing.assert_allclose(full.vertices, crop.vertices)
