"""Linear blend skinning as pure functions (the functional core of the hand layer).

Rest joint frames are axis-aligned (as in MANO/SMPL): a joint's rotation is
applied about the joint, in the parent-posed frame. Shapes: B batch, V
vertices, J joints, K betas.
"""

from __future__ import annotations

import torch


def blend_shapes(betas: torch.Tensor, template: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
    """template (N, 3) + dirs (N, 3, K) @ betas (B, K) -> (B, N, 3)."""
    return template + torch.einsum("bk,nck->bnc", betas, dirs)


def rigid_transforms(
    rotmats: torch.Tensor, joints: torch.Tensor, parents: list[int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward kinematics.

    Args:
        rotmats: (B, J, 3, 3) local rotations (joint 0: global orientation).
        joints: (B, J, 3) rest joint positions.
        parents: J parent ids, parents[0] == -1, each parent before its children.
    Returns:
        posed joints (B, J, 3) and skinning transforms (B, J, 4, 4) that take a
        rest-pose point to its posed position for a vertex bound to that joint.
    """
    b, j = joints.shape[:2]
    rel = joints.clone()
    rel[:, 1:] = joints[:, 1:] - joints[:, parents[1:]]
    local = torch.zeros(b, j, 4, 4, dtype=joints.dtype, device=joints.device)
    local[..., :3, :3] = rotmats
    local[..., :3, 3] = rel
    local[..., 3, 3] = 1.0
    world = [local[:, 0]]
    for i in range(1, j):
        world.append(world[parents[i]] @ local[:, i])
    world = torch.stack(world, dim=1)
    posed_joints = world[..., :3, 3]
    # Remove the rest position so the transform acts on rest-pose coordinates.
    skin = world.clone()
    skin[..., :3, 3] = posed_joints - (world[..., :3, :3] @ joints[..., None])[..., 0]
    return posed_joints, skin


def skin_vertices(vertices: torch.Tensor, weights: torch.Tensor, transforms: torch.Tensor):
    """LBS: vertices (B, V, 3), weights (V, J), transforms (B, J, 4, 4) -> (B, V, 3)."""
    t = torch.einsum("vj,bjrc->bvrc", weights, transforms)  # (B, V, 4, 4)
    return (t[..., :3, :3] @ vertices[..., None])[..., 0] + t[..., :3, 3]


def pose_feature(rotmats: torch.Tensor) -> torch.Tensor:
    """MANO's pose-corrective input: (R - I) of the non-root joints, (B, (J-1)*9)."""
    eye = torch.eye(3, dtype=rotmats.dtype, device=rotmats.device)
    return (rotmats[:, 1:] - eye).flatten(1)
