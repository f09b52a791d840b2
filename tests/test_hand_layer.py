"""The torch hand layer on the committed asset: rest pose, locality of joints, keypoints,
dtypes, axis-angle input, and left-hand mirroring."""

import numpy as np
import pytest
import torch

from handtex.assets import load_asset, make_asset
from handtex.mirror import mirror_faces, mirror_points, mirror_rotmat
from handtex.skeleton import MANO_JOINT_NAMES, MANO_TO_OPENPOSE
from training.hand import HandLayer
from training.rotations import axis_angle_to_matrix


@pytest.fixture(scope="module")
def asset():
    return load_asset()


@pytest.fixture(scope="module")
def layer(asset):
    return HandLayer(asset).double()


def zero_pose(b, dtype=torch.float64):
    eye = torch.eye(3, dtype=dtype)
    return eye.expand(b, 1, 3, 3).clone(), eye.expand(b, 15, 3, 3).clone()


def test_zero_pose_and_betas_give_the_rest_template(layer, asset):
    go, hp = zero_pose(2)
    out = layer(go, hp, torch.zeros(2, 10, dtype=torch.float64))
    np.testing.assert_allclose(out.vertices[1].numpy(), asset.vertices, atol=1e-6)
    np.testing.assert_allclose(out.joints[0].numpy(), asset.joints, atol=1e-6)
    assert out.vertices.shape == (2, asset.num_vertices, 3)
    assert out.keypoints.shape == (2, 21, 3)


def chain_of(joint: int) -> set[int]:
    """The joint and its descendants in MANO's tree."""
    from handtex.skeleton import MANO_PARENTS

    out = {joint}
    for j in range(joint + 1, 16):
        if MANO_PARENTS[j] in out:
            out.add(j)
    return out


@pytest.mark.parametrize("name", ["index1", "middle2", "pinky1", "ring3", "thumb1"])
def test_one_joint_moves_only_its_chain(layer, asset, name):
    j = MANO_JOINT_NAMES.index(name)
    go, hp = zero_pose(1)
    hp[0, j - 1] = axis_angle_to_matrix(torch.tensor([0.3, -0.2, 0.9], dtype=torch.float64))
    out = layer(go, hp)
    moved = np.linalg.norm(out.vertices[0].numpy() - asset.vertices, axis=1) > 1e-7
    chain = sorted(chain_of(j))
    skinned = asset.lbs_weights[:, chain].sum(1) > 1e-6
    assert moved.any()
    assert not (moved & ~skinned).any(), "a vertex outside the chain moved"
    assert moved[asset.lbs_weights[:, chain].sum(1) > 0.5].all()
    joints_moved = np.linalg.norm(out.joints[0].numpy() - asset.joints, axis=1) > 1e-7
    # A joint rotates its children, not itself.
    assert set(np.flatnonzero(joints_moved)) == set(chain) - {j}


def test_keypoints_follow_the_mesh(layer, asset):
    g = torch.Generator().manual_seed(0)
    go = axis_angle_to_matrix(torch.randn(3, 1, 3, generator=g, dtype=torch.float64))
    hp = axis_angle_to_matrix(0.4 * torch.randn(3, 15, 3, generator=g, dtype=torch.float64))
    betas = torch.randn(3, 10, generator=g, dtype=torch.float64)
    out = layer(go, hp, betas)
    tips = out.vertices[:, torch.as_tensor(asset.tip_vertex_ids)]
    full = torch.cat([out.joints, tips], dim=1)[:, torch.as_tensor(MANO_TO_OPENPOSE)]
    torch.testing.assert_close(out.keypoints, full)
    # A vertex bound rigidly to one joint keeps its distance to that joint.
    rigid = np.flatnonzero(asset.lbs_weights.max(1) > 0.999)
    owner = asset.lbs_weights[rigid].argmax(1)
    rest = layer(*zero_pose(3), betas)
    d_rest = (rest.vertices[:, rigid] - rest.joints[:, owner]).norm(dim=-1)
    d_posed = (out.vertices[:, rigid] - out.joints[:, owner]).norm(dim=-1)
    torch.testing.assert_close(d_posed, d_rest)


def test_axis_angle_input_equals_rotation_matrices(layer):
    g = torch.Generator().manual_seed(1)
    go_aa = torch.randn(2, 3, generator=g, dtype=torch.float64)
    hp_aa = 0.3 * torch.randn(2, 45, generator=g, dtype=torch.float64)
    a = layer(go_aa, hp_aa)
    b = layer(axis_angle_to_matrix(go_aa)[:, None], axis_angle_to_matrix(hp_aa.view(2, 15, 3)))
    torch.testing.assert_close(a.vertices, b.vertices)


def test_float32_and_float64_agree(asset):
    layer = HandLayer(asset)
    g = torch.Generator().manual_seed(2)
    hp = 0.3 * torch.randn(2, 45, generator=g)
    out32 = layer(torch.zeros(2, 3), hp)
    out64 = layer.double()(torch.zeros(2, 3, dtype=torch.float64), hp.double())
    assert out32.vertices.dtype == torch.float32
    torch.testing.assert_close(out32.vertices.double(), out64.vertices, atol=1e-6, rtol=0)


def test_betas_change_shape_but_not_the_wrist(layer):
    go, hp = zero_pose(1)
    out = layer(go, hp, torch.full((1, 10), 2.0, dtype=torch.float64))
    assert out.joints[0, 0].abs().max() < 1e-9
    rest = layer(go, hp)
    assert (out.vertices - rest.vertices).abs().max() > 1e-3


def mirrored_asset(asset):
    """A left hand: the right asset reflected through x = 0 (as MANO's left hand is)."""
    sign = np.array([-1.0, 1.0, 1.0])
    return make_asset(
        asset.name + "_left",
        asset.provenance,
        vertices=mirror_points(asset.vertices),
        faces=mirror_faces(asset.faces),
        uvs=asset.uvs,
        faces_uv=mirror_faces(asset.faces_uv),
        lbs_weights=asset.lbs_weights,
        joints=mirror_points(asset.joints),
        parents=asset.parents,
        shapedirs=asset.shapedirs * sign[:, None],
        joint_shapedirs=asset.joint_shapedirs * sign[:, None],
        tip_vertex_ids=asset.tip_vertex_ids,
        uv_mask=asset.uv_mask,
    )


def test_left_hand_mirroring_round_trips(layer, asset):
    """HaMeR's left-hand path: a left hand with pose R equals the mirror of the right hand
    posed with M R M, so un-mirroring a right-hand prediction gives the left hand."""
    left = HandLayer(mirrored_asset(asset)).double()
    g = torch.Generator().manual_seed(3)
    go = axis_angle_to_matrix(torch.randn(2, 1, 3, generator=g, dtype=torch.float64))
    hp = axis_angle_to_matrix(0.4 * torch.randn(2, 15, 3, generator=g, dtype=torch.float64))
    betas = torch.randn(2, 10, generator=g, dtype=torch.float64)
    left_out = left(go, hp, betas)
    right_out = layer(mirror_rotmat(go), mirror_rotmat(hp), betas)
    torch.testing.assert_close(mirror_points(right_out.vertices), left_out.vertices)
    torch.testing.assert_close(mirror_points(right_out.keypoints), left_out.keypoints)
    torch.testing.assert_close(mirror_rotmat(mirror_rotmat(go)), go)
