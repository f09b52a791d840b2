"""Held objects: closed outward meshes, placement on the palm side, determinism, and labels
from the z-buffer (what the object hides is occluded and off the hand mask)."""

from collections import Counter

import numpy as np
import pytest
import torch

from training.synth.engine import SynthConfig, SyntheticHands
from training.synth.held_objects import box, cylinder, draw_held_object, palm_frame, place, sphere
from training.synth.presets import PRESETS, preset

CROP = 64  # tiny crops keep the renders fast


def tiny(prob: float, **kw) -> SynthConfig:
    return SynthConfig(count=40, crop_size=CROP, held_object_prob=prob, **kw)


@pytest.fixture(scope="module")
def held():
    return SyntheticHands(tiny(1.0), seed=3)


def same_bytes(a, b) -> bool:
    aa, bb = a.arrays(), b.arrays()
    return aa.keys() == bb.keys() and all(
        np.asarray(aa[k]).tobytes() == np.asarray(bb[k]).tobytes() for k in aa
    )


@pytest.mark.parametrize(
    "mesh, volume",
    [
        (cylinder(0.03, 0.1), np.pi * 0.03**2 * 0.1),
        (cylinder(0.004, 0.12, 16), np.pi * 0.004**2 * 0.12),
        (sphere(0.05), 4 / 3 * np.pi * 0.05**3),
        (box((0.05, 0.1, 0.01)), 0.05 * 0.1 * 0.01),
    ],
)
def test_meshes_are_closed_and_face_outwards(mesh, volume):
    # Closed: every welded edge is used once each way (two faces, opposite orientations).
    f = mesh.welded
    edges = Counter(map(tuple, np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])))
    assert all(n == 1 and edges[(b, a)] == 1 for (a, b), n in edges.items())
    tri = mesh.vertices[mesh.faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert ((normal * tri.mean(1)).sum(1) > 0).all()  # convex, centred: outward = away from 0
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    assert 0.95 * volume < signed <= volume * 1.0001  # inscribed polygons: a bit under
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-9)
    assert ((mesh.normals * mesh.vertices).sum(1) >= -1e-12).all()
    assert mesh.uvs.min() >= 0.0 and mesh.uvs.max() <= 1.0


def test_palm_normal_points_out_of_the_palm_and_held_objects_sit_on_that_side(held):
    kp = held.layer(torch.zeros(1, 3), torch.zeros(1, 45), torch.zeros(1, 10)).keypoints[0]
    _, axes = palm_frame(kp.numpy().astype(np.float64))
    assert axes[2] @ np.array([0.0, 1.0, 0.0]) > 0.95  # the asset's palm normal is +y
    for i in range(10):
        sc = held._draw_scene(held.rng(i))
        obj = draw_held_object(np.random.default_rng(i), sc.keypoints_3d, front_prob=0.0)
        centre, (_, _, normal) = palm_frame(sc.keypoints_3d)
        assert obj.placement == "grasp"
        assert (obj.vertices[0].numpy().mean(0) - centre) @ normal > 0.0


def test_same_seed_and_index_give_the_same_object_and_image(held):
    again = SyntheticHands(tiny(1.0), seed=3)
    assert same_bytes(held[2], again[2])
    assert held.full_image(1).image.tobytes() == again.full_image(1).image.tobytes()


def test_objects_change_the_pixels_but_not_the_hand():
    plain, with_obj = SyntheticHands(tiny(0.0), seed=4), SyntheticHands(tiny(1.0), seed=4)
    changed = 0
    for i in range(4):
        a, b = plain[i], with_obj[i]
        for key in ("keypoints_2d", "keypoints_3d", "vertices", "texture", "intrinsics"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        changed += int(not np.array_equal(a.image, b.image))
        assert not (b.hand_mask & ~a.hand_mask).any()  # an object only takes hand pixels away
    assert changed >= 3


def test_off_draws_no_object_and_the_baseline_stays_off():
    assert PRESETS["baseline"]["held_object_prob"] == 0.0
    base = SyntheticHands(preset("baseline", count=4, crop_size=CROP), seed=1)
    off = SyntheticHands(tiny(0.0), seed=1)
    for ds in (base, off):
        assert all(
            ds.held_object(i, ds._draw_scene(ds.rng(i)).keypoints_3d) is None for i in range(4)
        )


def test_visible_keypoints_never_lie_on_object_pixels(held):
    shown = 0
    for i in range(8):
        s = held[i]
        px = np.floor(s.keypoints_2d[s.keypoint_visible, :2]).astype(int)
        assert s.hand_mask[px[:, 1], px[:, 0]].all()
        shown += len(px)
    assert shown > 20


def _block(kp: np.ndarray, towards_camera: float, side: float):
    """A grey cube of side `side` (m) on the camera ray through `kp` (3,), moved
    `towards_camera` (m, negative: behind) along it."""
    centre = kp * (1.0 - towards_camera / np.linalg.norm(kp))
    return place(box((side, side, side)), np.eye(3), centre, np.full((8, 8, 3), 0.5))


def test_an_object_in_front_occludes_the_keypoint_and_one_behind_does_not():
    ds = SyntheticHands(tiny(0.0, occluder_prob=0.0), seed=5)
    index = next(i for i in range(40) if ds[i].keypoint_visible[0])
    clear = ds[index]
    kp = clear.keypoints_3d[0, :3].astype(np.float64)
    ds.held_object = lambda i, k: _block(kp, 0.04, 0.02)
    front = ds.generate(index)
    ds.held_object = lambda i, k: _block(kp, -0.08, 0.06)
    behind = ds.generate(index)
    assert not front.keypoint_visible[0]
    x, y = np.floor(clear.keypoints_2d[0, :2]).astype(int)
    assert not front.hand_mask[y, x]
    np.testing.assert_array_equal(behind.keypoint_visible, clear.keypoint_visible)
    np.testing.assert_array_equal(behind.hand_mask, clear.hand_mask)
    assert not np.array_equal(behind.image, clear.image)  # seen around the hand
