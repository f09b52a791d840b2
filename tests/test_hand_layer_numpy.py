"""The numpy hand layer (`handtex.hand_layer`) equals the torch one (`training.hand`)."""

import numpy as np
import pytest
import torch

from handtex.assets import load_asset
from handtex.hand_layer import axis_angle_to_matrix, forward, matrix_to_axis_angle
from training.hand import HandLayer
from training.rotations import axis_angle_to_matrix as torch_axis_angle_to_matrix


@pytest.fixture(scope="module")
def asset():
    return load_asset()


def test_rodrigues_matches_torch_and_inverts():
    rng = np.random.default_rng(0)
    aa = np.concatenate([rng.normal(0, 1.0, (50, 3)), rng.normal(0, 1e-6, (5, 3))])
    r = axis_angle_to_matrix(aa)
    np.testing.assert_allclose(r, torch_axis_angle_to_matrix(torch.tensor(aa)).numpy(), atol=1e-12)
    np.testing.assert_allclose(axis_angle_to_matrix(matrix_to_axis_angle(r)), r, atol=1e-10)


@pytest.mark.parametrize("scale", [2.0, 1e-5, 0.0])
def test_one_rotation_takes_the_scalar_path_to_the_same_matrix(scale):
    aa = np.random.default_rng(5).normal(size=(7, 3)) * scale
    batched = axis_angle_to_matrix(aa)
    for v, r in zip(aa, batched, strict=True):
        np.testing.assert_allclose(axis_angle_to_matrix(v), r, atol=1e-15)
        assert axis_angle_to_matrix(v[None]).shape == (1, 3, 3)


def test_numpy_layer_equals_torch_layer(asset):
    rng = np.random.default_rng(1)
    go = rng.normal(0, 1.0, (4, 3))
    hp = rng.normal(0, 0.5, (4, 15, 3))
    betas = rng.normal(0, 1.0, (4, 10))
    ref = HandLayer(asset).double()(torch.tensor(go), torch.tensor(hp), torch.tensor(betas))
    out = forward(asset, go, hp, betas)
    np.testing.assert_allclose(out.vertices, ref.vertices.numpy(), atol=1e-6)
    np.testing.assert_allclose(out.joints, ref.joints.numpy(), atol=1e-6)
    np.testing.assert_allclose(out.keypoints, ref.keypoints.numpy(), atol=1e-6)
    np.testing.assert_allclose(out.transforms, ref.transforms.numpy(), atol=1e-6)
    # Rotation matrices in, unbatched in and out, and the keypoint-only fast path.
    one = forward(asset, axis_angle_to_matrix(go[2]), axis_angle_to_matrix(hp[2]), betas[2])
    np.testing.assert_allclose(one.vertices, out.vertices[2], atol=1e-9)
    fast = forward(asset, go, hp.reshape(4, 45), betas, skin=False)
    assert fast.vertices is None
    np.testing.assert_allclose(fast.keypoints, out.keypoints, atol=1e-12)


def test_zero_pose_is_the_rest_hand(asset):
    out = forward(asset, np.zeros(3), np.zeros((15, 3)))
    np.testing.assert_allclose(out.vertices, asset.vertices, atol=1e-6)
    np.testing.assert_allclose(out.joints, asset.joints, atol=1e-6)
    assert out.keypoints.shape == (21, 3)


def test_pose_correctives_match_torch(asset):
    """An asset with MANO-style posedirs (random here) skins the same in both layers."""
    import dataclasses

    rng = np.random.default_rng(2)
    posed = dataclasses.replace(
        asset, posedirs=rng.normal(0, 1e-3, (asset.num_vertices, 3, 135)).astype(np.float32)
    )
    go, hp, betas = rng.normal(0, 1, (2, 3)), rng.normal(0, 0.5, (2, 45)), rng.normal(0, 1, (2, 10))
    ref = HandLayer(posed).double()(torch.tensor(go), torch.tensor(hp), torch.tensor(betas))
    out = forward(posed, go, hp, betas)
    np.testing.assert_allclose(out.vertices, ref.vertices.numpy(), atol=1e-6)
    fast = forward(posed, go, hp, betas, skin=False)
    np.testing.assert_allclose(fast.keypoints, ref.keypoints.numpy(), atol=1e-6)
