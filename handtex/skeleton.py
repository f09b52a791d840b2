"""Joint names and orders: MANO's 16 joints and the 21 OpenPose keypoints.

MANO order (what the hand layer and the pose parameters use): wrist, then
index, middle, pinky, ring, thumb with 3 joints each (MCP/PIP/DIP; CMC/MCP/IP
for the thumb). OpenPose order (what keypoints use): wrist, then thumb, index,
middle, ring, pinky, 4 points each, the 4th being a fingertip *vertex*.
"""

from __future__ import annotations

import numpy as np

MANO_JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "index1",
    "index2",
    "index3",
    "middle1",
    "middle2",
    "middle3",
    "pinky1",
    "pinky2",
    "pinky3",
    "ring1",
    "ring2",
    "ring3",
    "thumb1",
    "thumb2",
    "thumb3",
)
NUM_JOINTS = 16
NUM_HAND_POSE_JOINTS = 15  # every joint but the wrist (whose rotation is global_orient)
NUM_BETAS = 10

# Kinematic tree of MANO's 16 joints (-1: root).
MANO_PARENTS = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], dtype=np.int64)

# Fingertip vertices are stored per asset in this finger order.
FINGERTIP_ORDER: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")

OPENPOSE_KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb1",
    "thumb2",
    "thumb3",
    "thumb4",
    "index1",
    "index2",
    "index3",
    "index4",
    "middle1",
    "middle2",
    "middle3",
    "middle4",
    "ring1",
    "ring2",
    "ring3",
    "ring4",
    "pinky1",
    "pinky2",
    "pinky3",
    "pinky4",
)
NUM_KEYPOINTS = 21

# Index into concat([16 MANO joints, 5 fingertips in FINGERTIP_ORDER]) giving the
# 21 keypoints in OpenPose order (the same table HaMeR applies to MANO's output).
MANO_TO_OPENPOSE = np.array(
    [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20], dtype=np.int64
)

# The 20 bones of the OpenPose keypoints as (parent, child): each finger chains from the wrist.
OPENPOSE_BONES: tuple[tuple[int, int], ...] = tuple(
    (0 if j == 0 else 4 * f + j, 4 * f + j + 1) for f in range(5) for j in range(4)
)

# MANO's own fingertip vertex ids (thumb, index, middle, ring, pinky), as HaMeR uses.
MANO_FINGERTIP_VERTEX_IDS = np.array([745, 317, 444, 556, 673], dtype=np.int64)

# The finger each non-wrist MANO joint belongs to, for chain-level queries.
JOINT_FINGER: tuple[str, ...] = ("wrist",) + tuple(n.rstrip("123") for n in MANO_JOINT_NAMES[1:])


def keypoints_from_joints(joints: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """Joints (..., 16, 3) and fingertips (..., 5, 3) -> OpenPose keypoints (..., 21, 3)."""
    return np.concatenate([joints, tips], axis=-2)[..., MANO_TO_OPENPOSE, :]
