"""The hand layer in numpy: linear blend skinning on a `HandAsset` (twin of training.hand).

Same model as the torch `training.hand.HandLayer` (a test holds them equal): MANO joint
order, zero pose = the asset's flat rest hand, rest joint frames axis-aligned, a joint's
rotation applied about the joint in its parent's posed frame; 16 joints + 5 fingertip
vertices -> 21 OpenPose keypoints (`handtex.skeleton.MANO_TO_OPENPOSE`). Float64 inside.
Shapes: B batch (optional: unbatched inputs give unbatched outputs), V vertices, J = 16
joints, K = 10 betas. `forward(..., skin=False)` skins only the fingertip vertices, the
fast path a fit needs for keypoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from handtex.assets import HandAsset
from handtex.skeleton import MANO_TO_OPENPOSE, NUM_BETAS, NUM_HAND_POSE_JOINTS


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues: (..., 3) -> (..., 3, 3), exact near zero (series terms)."""
    aa = np.asarray(axis_angle, np.float64)
    if aa.size == 3:  # one rotation (the fit's increments, per step): scalars, not arrays
        return _one_axis_angle(*aa.reshape(3).tolist()).reshape(*aa.shape[:-1], 3, 3)
    theta2 = np.sum(aa * aa, axis=-1)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    x, y, z = aa[..., 0], aa[..., 1], aa[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(*aa.shape[:-1], 3, 3)
    return np.eye(3) + a * k + b * (k @ k)


def _one_axis_angle(x: float, y: float, z: float) -> np.ndarray:
    """`axis_angle_to_matrix` of one vector, in Python floats (a tenth of the array path's
    cost at this size), the same formula and series."""
    theta2 = x * x + y * y + z * z
    if theta2 < 1e-8:
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    return np.array(
        [
            [1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
            [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
            [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)],
        ]
    )


def matrix_to_axis_angle(rotmat: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) axis-angle, angle in [0, pi] (nearest rotation if not exact)."""
    r = np.asarray(rotmat, np.float64)
    return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(*r.shape[:-2], 3)


def blend_shapes(betas: np.ndarray, template: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """template (N, 3) + dirs (N, 3, K) @ betas (B, K) -> (B, N, 3)."""
    return template + np.einsum("bk,nck->bnc", betas, dirs)


def rigid_transforms(
    rotmats: np.ndarray, joints: np.ndarray, parents: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward kinematics.

    Args:
        rotmats: (B, J, 3, 3) local rotations (joint 0: global orientation).
        joints: (B, J, 3) rest joint positions.
        parents: (J,) parent ids, parents[0] == -1, each parent before its children.
    Returns:
        posed joints (B, J, 3), and the skinning transforms as rotations (B, J, 3, 3) and
        translations (B, J, 3): a rest-pose point p bound to joint j goes to R_j p + t_j.
    """
    b, j = joints.shape[:2]
    rot = np.empty((b, j, 3, 3))
    posed = np.empty((b, j, 3))
    rot[:, 0] = rotmats[:, 0]
    posed[:, 0] = joints[:, 0]
    # Joints at the same depth of the tree move together (a hand: three steps, not fifteen).
    for ids, par in joint_levels(tuple(np.asarray(parents).tolist())):
        rot[:, ids] = rot[:, par] @ rotmats[:, ids]
        rel = joints[:, ids] - joints[:, par]
        posed[:, ids] = posed[:, par] + (rot[:, par] @ rel[..., None])[..., 0]
    trans = posed - (rot @ joints[..., None])[..., 0]
    return posed, rot, trans


@lru_cache(maxsize=16)
def joint_levels(parents: tuple[int, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Non-root joints grouped by depth in the tree: [(ids, their parents), ...], root first."""
    depth = [0] * len(parents)
    for i in range(1, len(parents)):
        depth[i] = depth[parents[i]] + 1
    out = []
    for d in range(1, max(depth) + 1):
        ids = np.array([i for i in range(len(parents)) if depth[i] == d])
        out.append((ids, np.array([parents[i] for i in ids])))
    return out


def skin_vertices(
    vertices: np.ndarray, weights: np.ndarray, rot: np.ndarray, trans: np.ndarray
) -> np.ndarray:
    """LBS: vertices (B, V, 3), weights (V, J), transforms (B, J, 3, 3) + (B, J, 3) -> (B, V, 3)."""
    b, j = rot.shape[:2]
    r = (weights @ rot.reshape(b, j, 9)).reshape(b, -1, 3, 3)
    return (r @ vertices[..., None])[..., 0] + weights @ trans


def pose_feature(rotmats: np.ndarray) -> np.ndarray:
    """MANO's pose-corrective input: (R - I) of the non-root joints, (B, (J-1)*9)."""
    return (rotmats[:, 1:] - np.eye(3)).reshape(rotmats.shape[0], -1)


@dataclass(frozen=True)
class HandArrays:
    """An asset's arrays in float64, in the layout the functions take (built once per asset)."""

    v_template: np.ndarray  # (V, 3)
    shapedirs: np.ndarray  # (V, 3, K)
    j_template: np.ndarray  # (J, 3)
    j_shapedirs: np.ndarray  # (J, 3, K)
    lbs_weights: np.ndarray  # (V, J)
    parents: np.ndarray  # (J,)
    tip_vertex_ids: np.ndarray  # (5,)
    posedirs: np.ndarray | None  # (P, V*3) as MANO applies it, or None


@lru_cache(maxsize=8)
def hand_arrays(asset: HandAsset) -> HandArrays:
    """The float64 arrays of `asset` (cached: assets compare by identity)."""
    posedirs = None
    if asset.posedirs is not None:
        p = asset.posedirs.shape[-1]
        posedirs = asset.posedirs.reshape(-1, p).T.astype(np.float64)
    f = np.float64
    return HandArrays(
        v_template=asset.vertices.astype(f),
        shapedirs=asset.shapedirs.astype(f),
        j_template=asset.joints.astype(f),
        j_shapedirs=asset.joint_shapedirs.astype(f),
        lbs_weights=asset.lbs_weights.astype(f),
        parents=np.asarray(asset.parents, np.int64),
        tip_vertex_ids=np.asarray(asset.tip_vertex_ids, np.int64),
        posedirs=posedirs,
    )


@dataclass
class HandOutput:
    """vertices (B, V, 3) (None when not skinned), joints (B, 16, 3), keypoints (B, 21, 3),
    transforms (B, 16, 4, 4); without the batch dimension for unbatched inputs."""

    vertices: np.ndarray | None
    joints: np.ndarray
    keypoints: np.ndarray
    transforms: np.ndarray


def _rotmats(rot: np.ndarray, batch: int, num_joints: int) -> np.ndarray:
    """(B, J, 3, 3), (J, 3, 3), (B, J, 3), (B, J*3), (J*3,) ... -> (B, J, 3, 3)."""
    rot = np.asarray(rot, np.float64)
    if rot.shape[-2:] == (3, 3) and rot.size == batch * num_joints * 9:
        return rot.reshape(batch, num_joints, 3, 3)
    return axis_angle_to_matrix(rot.reshape(batch, num_joints, 3))


def forward(
    asset: HandAsset,
    global_orient: np.ndarray,
    hand_pose: np.ndarray,
    betas: np.ndarray | None = None,
    skin: bool = True,
) -> HandOutput:
    """Pose and shape -> posed hand in the hand frame (wrist joint at the origin).

    Args:
        asset: the hand (its float64 arrays are cached, see `hand_arrays`).
        global_orient: (B, 3, 3), (B, 1, 3, 3) or axis-angle (B, 3); or unbatched.
        hand_pose: (B, 15, 3, 3) or axis-angle (B, 15, 3) / (B, 45); or unbatched
            (15, 3, 3) / (15, 3) / (45,), which makes every output unbatched.
        betas: (B, 10) or (10,); zeros when None.
        skin: False skins only the 5 fingertip vertices (`vertices` is then None).
    """
    arr = hand_arrays(asset)
    hp = np.asarray(hand_pose, np.float64)
    n = NUM_HAND_POSE_JOINTS
    unbatched = hp.shape in ((n, 3, 3), (n, 3), (n * 3,))
    batch = 1 if unbatched else hp.shape[0]
    rotmats = np.concatenate(
        [_rotmats(global_orient, batch, 1), _rotmats(hp, batch, n)], axis=1
    )  # (B, 16, 3, 3)
    betas = np.zeros((batch, NUM_BETAS)) if betas is None else np.asarray(betas, np.float64)
    betas = betas.reshape(batch, -1)
    j_rest = blend_shapes(betas, arr.j_template, arr.j_shapedirs)
    joints, rot, trans = rigid_transforms(rotmats, j_rest, arr.parents)
    if skin:
        v_shaped = blend_shapes(betas, arr.v_template, arr.shapedirs)
        if arr.posedirs is not None:
            v_shaped = v_shaped + (pose_feature(rotmats) @ arr.posedirs).reshape(batch, -1, 3)
        vertices = skin_vertices(v_shaped, arr.lbs_weights, rot, trans)
        tips = vertices[:, arr.tip_vertex_ids]
    else:
        vertices = None
        ids = arr.tip_vertex_ids
        v_tips = blend_shapes(betas, arr.v_template[ids], arr.shapedirs[ids])
        if arr.posedirs is not None:
            cols = (ids[:, None] * 3 + np.arange(3)).reshape(-1)
            v_tips = v_tips + (pose_feature(rotmats) @ arr.posedirs[:, cols]).reshape(batch, -1, 3)
        tips = skin_vertices(v_tips, arr.lbs_weights[ids], rot, trans)
    keypoints = np.concatenate([joints, tips], axis=1)[:, MANO_TO_OPENPOSE]
    transforms = np.zeros((batch, rot.shape[1], 4, 4))
    transforms[..., :3, :3] = rot
    transforms[..., :3, 3] = trans
    transforms[..., 3, 3] = 1.0
    out = HandOutput(vertices, joints, keypoints, transforms)
    if unbatched:
        out = HandOutput(
            None if vertices is None else vertices[0], joints[0], keypoints[0], transforms[0]
        )
    return out
