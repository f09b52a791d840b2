"""`HandLayer`: a MANO-compatible hand model on any HandAsset (torch module).

Inputs as HaMeR's MANO layer takes them: `global_orient` (B, 1, 3, 3),
`hand_pose` (B, 15, 3, 3) in MANO's joint order, `betas` (B, 10); axis-angle
(B, 3) / (B, 45) is accepted too. Zero pose is the asset's flat rest hand
(MANO's `flat_hand_mean=True`). Output joints are the 16 MANO joints;
keypoints are the 21 OpenPose points (joints + fingertip vertices).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from handtex.assets import HandAsset, load_asset
from handtex.skeleton import MANO_TO_OPENPOSE, NUM_BETAS, NUM_HAND_POSE_JOINTS
from training.hand.lbs import blend_shapes, pose_feature, rigid_transforms, skin_vertices
from training.rotations import axis_angle_to_matrix


@dataclass
class HandOutput:
    """vertices (B, V, 3), joints (B, 16, 3), keypoints (B, 21, 3), transforms (B, 16, 4, 4)."""

    vertices: torch.Tensor
    joints: torch.Tensor
    keypoints: torch.Tensor
    transforms: torch.Tensor


def as_rotmats(rot: torch.Tensor, num_joints: int) -> torch.Tensor:
    """(B, J, 3, 3), (B, J, 3) or (B, J*3) -> (B, J, 3, 3)."""
    if rot.shape[-2:] == (3, 3):
        return rot.reshape(-1, num_joints, 3, 3)
    return axis_angle_to_matrix(rot.reshape(-1, num_joints, 3))


class HandLayer(nn.Module):
    """Thin module: asset arrays as buffers, forward calls the functions in `lbs`."""

    def __init__(self, asset: HandAsset | str | None = None):
        super().__init__()
        asset = load_asset() if asset is None else asset
        asset = load_asset(asset) if isinstance(asset, str) else asset
        self.asset_name = asset.name
        self.asset_sha256 = asset.sha256
        self.parents = [int(p) for p in asset.parents]
        f = torch.float32
        self.register_buffer("v_template", torch.as_tensor(asset.vertices, dtype=f))
        self.register_buffer("shapedirs", torch.as_tensor(asset.shapedirs, dtype=f))
        self.register_buffer("j_template", torch.as_tensor(asset.joints, dtype=f))
        self.register_buffer("j_shapedirs", torch.as_tensor(asset.joint_shapedirs, dtype=f))
        self.register_buffer("lbs_weights", torch.as_tensor(asset.lbs_weights, dtype=f))
        self.register_buffer("faces", torch.as_tensor(asset.faces, dtype=torch.long))
        self.register_buffer("tip_vertex_ids", torch.as_tensor(asset.tip_vertex_ids))
        self.register_buffer("openpose_index", torch.as_tensor(MANO_TO_OPENPOSE))
        posedirs = None
        if asset.posedirs is not None:  # (V, 3, P) -> (P, V*3) as MANO applies it
            p = asset.posedirs.shape[-1]
            posedirs = torch.as_tensor(asset.posedirs.reshape(-1, p).T.copy(), dtype=f)
        self.register_buffer("posedirs", posedirs)

    def forward(
        self,
        global_orient: torch.Tensor,
        hand_pose: torch.Tensor,
        betas: torch.Tensor | None = None,
    ) -> HandOutput:
        """Pose and shape -> posed mesh in the hand frame (wrist at the origin).

        Args:
            global_orient: (B, 1, 3, 3) or axis-angle (B, 3).
            hand_pose: (B, 15, 3, 3) or axis-angle (B, 45) / (B, 15, 3).
            betas: (B, 10), zeros when None.
        """
        go = as_rotmats(global_orient, 1)
        hp = as_rotmats(hand_pose, NUM_HAND_POSE_JOINTS)
        rotmats = torch.cat([go, hp], dim=1)
        b = rotmats.shape[0]
        if betas is None:
            betas = rotmats.new_zeros(b, NUM_BETAS)
        dtype = rotmats.dtype
        v_shaped = blend_shapes(betas, self.v_template.to(dtype), self.shapedirs.to(dtype))
        j_rest = blend_shapes(betas, self.j_template.to(dtype), self.j_shapedirs.to(dtype))
        if self.posedirs is not None:
            offsets = pose_feature(rotmats) @ self.posedirs.to(dtype)
            v_shaped = v_shaped + offsets.reshape(b, -1, 3)
        joints, transforms = rigid_transforms(rotmats, j_rest, self.parents)
        vertices = skin_vertices(v_shaped, self.lbs_weights.to(dtype), transforms)
        tips = vertices[:, self.tip_vertex_ids]
        keypoints = torch.cat([joints, tips], dim=1)[:, self.openpose_index]
        return HandOutput(
            vertices=vertices, joints=joints, keypoints=keypoints, transforms=transforms
        )
