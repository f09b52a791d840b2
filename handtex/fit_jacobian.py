"""The analytic Jacobian of the fit's 21 keypoints with respect to its parameters.

`handtex.fit` solves for x = [t (3), w (3), angles (45), betas (10)]: the translation, a
left increment exp(w) R_ref of the global orientation, the 15 joints' anatomical angles
(flexion, abduction, twist; `PosePrior.angles_to_rotmats`) and the shape. Why analytic:
forward differences need 62 evaluations of the hand per iteration; that was most of the
fit's time (issue 25), and this costs about one.

The geometry, once (G_j: joint j's posed rotation, p_j its posed position, par(j) its parent):
- Each keypoint, with its definition offset (`HandFitter.offsets`), is a point rigidly
  attached to one joint frame f: a joint keypoint p_j to its parent's frame, which places
  it; a fingertip vertex to the joint it is skinned to; the offset rides on the same bone
  (`handtex.fit.keypoint_bone_frames`). `keypoint_frames` checks this per asset.
- A parameter that rotates joint i's frame about the axis omega (in the camera's axes)
  moves every point attached to a frame below i (i included) by omega x (x - p_i).
- Axes: the global increment's three are the camera's own (at w = 0, where the fit
  evaluates it: it re-bases R_ref after each step). Joint i's local rotation is
  L = B Rx(f) Ry(a) Rz(-t) B^T (B: the joint's anatomical basis), so
  omega_f = G_par B e_x, omega_a = G_par B Rx(f) e_y, omega_t = -G_par B Rx(f) Ry(a) e_z.
- The shape moves the rest joints and tip vertices linearly (the asset's shapedirs); the
  posed keypoints follow through the fixed rotations: dp_j = dp_par + G_par (dJ_j - dJ_par),
  a tip's dq = dp_f + G_f (dv - dJ_f).

Valid for assets without pose correctives (`asset.posedirs is None`, e.g. the embedded
anny hand) whose keypoints each ride on one bone: MANO's posedirs move the tips with the
pose as well, and `handtex.fit` falls back to forward differences for any other asset.
`tests/test_fit_jacobian.py` holds this equal to forward differences.
"""

from __future__ import annotations

import numpy as np

from handtex.assets import HandAsset
from handtex.hand_layer import hand_arrays, joint_levels
from handtex.pose_prior import PosePrior
from handtex.skeleton import MANO_TO_OPENPOSE, NUM_BETAS

NUM_JOINTS = 16


def keypoint_frames(asset: HandAsset, bone_frames: np.ndarray) -> np.ndarray | None:
    """(21,) the one joint frame that carries each keypoint, point and definition offset, or
    None when some keypoint is not a point of a single bone (then `KeypointJacobian` does
    not apply). A joint keypoint is placed by its parent's frame; a fingertip vertex must be
    skinned to one joint alone; each offset must ride on that same frame."""
    arr = hand_arrays(asset)
    frames = np.empty(21, np.int64)
    for k, j in enumerate(MANO_TO_OPENPOSE):
        if j < NUM_JOINTS:
            frames[k] = max(int(arr.parents[j]), 0)
        else:
            w = arr.lbs_weights[arr.tip_vertex_ids[j - NUM_JOINTS]]
            if np.count_nonzero(w) != 1:
                return None
            frames[k] = int(np.flatnonzero(w)[0])
    return frames if np.array_equal(frames, np.asarray(bone_frames)) else None


class KeypointJacobian:
    """d(keypoints)/d(w, angles, betas) of one asset whose keypoints each ride on one bone
    (`keypoint_frames`), with its prior's bases."""

    def __init__(self, asset: HandAsset, prior: PosePrior, frames: np.ndarray):
        """frames (21,): `keypoint_frames` of the asset and the fitter's offsets' frames."""
        if asset.posedirs is not None:
            raise ValueError("KeypointJacobian: an asset with pose correctives (posedirs)")
        arr = hand_arrays(asset)
        self.parents = arr.parents
        self.levels = joint_levels(tuple(int(p) for p in arr.parents))
        self.bases = prior.bases  # (15, 3, 3)
        self.frames = np.asarray(frames, np.int64)
        # moves[k, i]: rotating joint i moves keypoint k (i is its frame or an ancestor).
        anc = np.eye(NUM_JOINTS, dtype=bool)
        for f in range(NUM_JOINTS):
            p = int(arr.parents[f])
            while p >= 0:
                anc[p, f] = True
                p = int(arr.parents[p])
        self.moves = anc[:, self.frames].T.astype(np.float64)[..., None]  # (21, 16, 1)
        mano = np.asarray(MANO_TO_OPENPOSE, np.int64)
        self.joint_kp = np.flatnonzero(mano < NUM_JOINTS)
        self.joint_of = mano[self.joint_kp]
        self.tip_kp = np.flatnonzero(mano >= NUM_JOINTS)
        self.j_shapedirs = arr.j_shapedirs  # (16, 3, K)
        # a tip's rest vertex minus its frame's rest joint, per beta: (5, 3, K)
        self.tip_dirs = (
            arr.shapedirs[arr.tip_vertex_ids[mano[self.tip_kp] - NUM_JOINTS]]
            - (arr.j_shapedirs[self.frames[self.tip_kp]])
        )

    def __call__(
        self, rot: np.ndarray, joints: np.ndarray, keypoints: np.ndarray, angles: np.ndarray
    ) -> np.ndarray:
        """(21, 3, 58): d(keypoints, camera axes, before translation)/d(w, angles, betas).

        Args:
            rot: (16, 3, 3) the posed joint rotations G_j; joints: (16, 3) posed p_j;
            keypoints: (21, 3) the keypoints as the fit matches them (offsets applied);
            angles: (15, 3) the anatomical angles there.
        """
        # A keypoint rides on its frame: a joint i at or above that frame moves it by
        # omega x (x_k - p_i).
        lever = (self.moves * (keypoints[:, None, :] - joints[None]))[:, :, None, :]
        axes = self._axes(rot, angles)[None]  # (1, 16, 3 dofs, 3)
        # omega x lever, (21, 16, 3 dofs, 3), by components (np.cross costs twice as much)
        d_rot = np.empty((21, NUM_JOINTS, 3, 3))
        for c, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
            d_rot[..., c] = axes[..., i] * lever[..., j] - axes[..., j] * lever[..., i]
        jac = np.empty((21, 3, 3 + 45 + NUM_BETAS))
        jac[..., :48] = d_rot.reshape(21, 48, 3).transpose(0, 2, 1)
        jac[..., 48:] = self._shape(rot)
        return jac

    def _axes(self, rot: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """(16, 3, 3) the rotation axis of each dof in camera axes: the root's (the global
        increment w) then each joint's flexion, abduction, twist."""
        f, a = angles[:, 0], angles[:, 1]
        cf, sf, ca, sa = np.cos(f), np.sin(f), np.cos(a), np.sin(a)
        local = np.zeros((15, 3, 3))
        local[:, 0, 0] = 1.0  # e_x
        local[:, 1, 1], local[:, 1, 2] = cf, sf  # Rx(f) e_y
        local[:, 2] = -np.stack([sa, -sf * ca, cf * ca], -1)  # -Rx(f) Ry(a) e_z (twist = -g)
        axes = np.empty((NUM_JOINTS, 3, 3))
        axes[0] = np.eye(3)
        # omega = G_par B local: (15, 3, 3) @ (15, 3, 3) @ (15, 3 dofs, 3)^T
        axes[1:] = np.swapaxes(rot[self.parents[1:]] @ self.bases @ np.swapaxes(local, 1, 2), 1, 2)
        return axes

    def _shape(self, rot: np.ndarray) -> np.ndarray:
        """(21, 3, 10) d(keypoints)/d(betas) through the fixed rotations: the offsets do not
        depend on the shape."""
        dj = self.j_shapedirs  # (16, 3, K)
        dp = np.empty_like(dj)
        dp[0] = dj[0]
        for ids, par in self.levels:
            dp[ids] = dp[par] + rot[par] @ (dj[ids] - dj[par])
        out = np.empty((21, 3, NUM_BETAS))
        out[self.joint_kp] = dp[self.joint_of]
        f = self.frames[self.tip_kp]
        out[self.tip_kp] = dp[f] + rot[f] @ self.tip_dirs  # dq = dp_f + G_f (dv - dJ_f)
        return out
