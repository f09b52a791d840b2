"""Anatomically limited hand poses, shapes and global rotations (numpy: synthetic data, fit).

Joint angles are drawn in each joint's *anatomical frame* (flexion, abduction,
twist) and converted to the axis-angle rotations the hand layer takes (MANO joint
order, asset frame). The frame of joint j is built from the rest asset: the bone
axis `a` (joint -> child joint, or fingertip for the last joint), the flexion axis
`a x n` that turns the bone towards the palm normal n (+y), and the abduction axis
n. Flexion > 0 curls towards the palm. Limits are typical active ranges of motion
(degrees), widened a little: a prior, not a biomechanical model.

Angles are zero at the asset's rest pose. The embedded hand's rest pose is curled (its PIPs
bend 7-12 degrees against their proximal bones, the thumb's IP 13 degrees sideways:
`rest_angles`), so ranges about 0 are ranges about that curl, and a straight finger lies
outside them. `PosePrior.from_asset(asset, neutral="straight")` holds the ranges about the
straight finger instead, and centres its open hand there. The default, "rest", is the prior
every committed model was trained with (bench/results/fit.md, eleventh session).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from handtex.assets import HandAsset
from handtex.skeleton import FINGERTIP_ORDER, MANO_JOINT_NAMES, MANO_PARENTS, NUM_BETAS

PALM_NORMAL = np.array([0.0, 1.0, 0.0])  # the asset frame's palm direction (right hand)
NEUTRALS = ("rest", "straight")  # what the joint ranges are about (`PosePrior.from_asset`)


def check_neutral(value: str, name: str = "neutral") -> str:
    """`value` if it is one of `NEUTRALS`, else a ValueError naming `name` (a config's key)."""
    if value not in NEUTRALS:
        raise ValueError(f"{name}: expected one of {NEUTRALS}, got {value!r}")
    return value


# (flexion, abduction, twist) ranges in degrees per joint level; the thumb has its own.
FINGER_LIMITS = {
    1: ((-25.0, 95.0), (-22.0, 22.0), (-8.0, 8.0)),  # MCP
    2: ((-5.0, 110.0), (-4.0, 4.0), (-4.0, 4.0)),  # PIP
    3: ((-10.0, 85.0), (-3.0, 3.0), (-3.0, 3.0)),  # DIP
}
THUMB_LIMITS = {
    1: ((-25.0, 55.0), (-35.0, 45.0), (-25.0, 25.0)),  # CMC
    2: ((-15.0, 65.0), (-12.0, 12.0), (-8.0, 8.0)),  # MCP
    3: ((-20.0, 85.0), (-4.0, 4.0), (-4.0, 4.0)),  # IP
}


def joint_limits(name: str) -> np.ndarray:
    """(3, 2) degree ranges (flexion, abduction, twist) of a MANO joint name."""
    level = int(name[-1])
    table = THUMB_LIMITS if name.startswith("thumb") else FINGER_LIMITS
    return np.asarray(table[level])


def anatomical_frames(asset: HandAsset) -> np.ndarray:
    """Per non-wrist joint, the orthonormal (flexion, abduction, twist) axes as columns.

    Abduction is about the palm normal side: > 0 turns a finger towards the little
    finger. (The three columns form a left-handed set; each is used as an axis alone.)

    Returns:
        (15, 3, 3) in MANO order of joints 1..15.
    """
    children = {int(p): j for j, p in enumerate(MANO_PARENTS) if p >= 0}
    joints, vertices = asset.joints.astype(np.float64), asset.vertices.astype(np.float64)
    frames = []
    for j in range(1, 16):
        name = MANO_JOINT_NAMES[j]
        if j in children:
            end = joints[children[j]]
        else:
            finger = name.rstrip("123")
            end = vertices[asset.tip_vertex_ids[FINGERTIP_ORDER.index(finger)]]
        a = end - joints[j]
        a /= np.linalg.norm(a)
        normal = PALM_NORMAL
        if name.startswith("thumb"):
            # The thumb lies on the palm's edge and flexes across it, towards the little
            # finger: its "palm" is the direction to the palm centre (middle MCP) side.
            normal = joints[MANO_JOINT_NAMES.index("middle1")] - joints[j]
            normal = normal - a * (normal @ a) + PALM_NORMAL * 0.5
        flex = np.cross(a, normal)
        flex /= np.linalg.norm(flex)
        abd = np.cross(flex, a)
        frames.append(np.stack([flex, abd, a], axis=1))
    return np.asarray(frames)


def rest_angles(asset: HandAsset, prior: PosePrior) -> np.ndarray:
    """(15, 3) radians, MANO order of joints 1..15: the anatomical (flexion, abduction) of
    each joint in the asset's rest pose, measured as the bend of its bone against its
    parent bone (wrist -> MCP for a finger's MCP joint); twist 0. The thumb's CMC gets 0:
    its parent bone (wrist -> CMC) is no straight neutral for the thumb's metacarpal.
    Posing a hand at `-rest_angles` (the prior's angles) makes each bone continue its
    parent's: a straight finger.

    Args:
        prior: any prior of the asset (only its joint bases are used).
    """
    joints = asset.joints.astype(np.float64)
    parent_bones = joints[1:] - joints[list(MANO_PARENTS[1:])]
    parent_bones /= np.linalg.norm(parent_bones, axis=-1, keepdims=True)
    out = np.zeros((15, 3))
    # minus the (flexion, abduction) that turn each rest bone onto its parent bone
    out[:, :2] = -prior.bone_direction_angles(parent_bones)
    out[MANO_JOINT_NAMES.index("thumb1") - 1] = 0.0
    return out


def _stack3(*entries: np.ndarray) -> np.ndarray:
    """Nine (...) arrays, row-major -> (..., 3, 3)."""
    return np.stack(entries, axis=-1).reshape(*entries[0].shape, 3, 3)


@dataclass
class PosePrior:
    """Draws hand poses (15, 3) axis-angle within anatomical limits.

    Modes: `uniform` (independent angles inside the limits, DIP coupled to PIP),
    `grasp` (one closure per finger with noise, the thumb opposing), `open`
    (near the neutral, with noise). `mode_probs` mixes them. `neutral` (15, 3) radians:
    the pose the limits are ranges about and the open hand's centre, in the prior's angles
    (zero at the asset's rest pose; `from_asset`'s `neutral`).
    """

    frames: np.ndarray
    limits: np.ndarray  # (15, 3, 2) radians
    mode_probs: tuple[float, float, float] = (0.4, 0.4, 0.2)
    neutral: np.ndarray | None = None  # None: the rest pose (zeros)

    @classmethod
    def from_asset(cls, asset: HandAsset, neutral: str = "rest", **kw) -> PosePrior:
        """The prior of `asset`. neutral: "rest" (the ranges about the asset's rest pose) or
        "straight" (about the straight finger: `rest_angles`, module docstring)."""
        check_neutral(neutral)
        lim = np.deg2rad(np.stack([joint_limits(MANO_JOINT_NAMES[j]) for j in range(1, 16)]))
        prior = cls(anatomical_frames(asset), lim, **kw)
        if neutral == "rest":
            return prior
        centre = -rest_angles(asset, prior)
        return dataclasses.replace(prior, limits=lim + centre[..., None], neutral=centre)

    def angles_to_rotmats(self, angles: np.ndarray) -> np.ndarray:
        """Anatomical angles (..., 15, 3) (flex, abd, twist, radians) -> rotations (..., 15, 3, 3).

        Applied as twist, then abduction, then flexion, about the joint's fixed axes:
        R = R(flex axis, f) R(abd axis, a) R(bone axis, t). In the right-handed basis
        B = [flex, abd, -bone] of the joint this is B Rx(f) Ry(a) Rz(-t) B^T.
        """
        ang = np.asarray(angles, np.float64)
        c, s = np.cos(ang), np.sin(ang)
        c0, c1, cg = c[..., 0], c[..., 1], c[..., 2]
        s0, s1, sg = s[..., 0], s[..., 1], -s[..., 2]  # g = -twist (see above)
        m = np.stack(
            [
                c1 * cg,
                -c1 * sg,
                s1,
                c0 * sg + s0 * s1 * cg,
                c0 * cg - s0 * s1 * sg,
                -s0 * c1,
                s0 * sg - c0 * s1 * cg,
                s0 * cg + c0 * s1 * sg,
                c0 * c1,
            ],
            axis=-1,
        ).reshape(*ang.shape[:-1], 3, 3)
        return self.bases @ m @ self.bases_t

    def rotmats_to_angles(self, rotmats: np.ndarray) -> np.ndarray:
        """Inverse of `angles_to_rotmats` (..., 15, 3, 3) -> (..., 15, 3), |abduction| < 90 deg.

        Not clipped to the limits: a rotation outside them gives angles outside them.
        """
        m = self.bases_t @ np.asarray(rotmats, np.float64) @ self.bases
        flex = np.arctan2(-m[..., 1, 2], m[..., 2, 2])
        abd = np.arcsin(np.clip(m[..., 0, 2], -1.0, 1.0))
        twist = -np.arctan2(-m[..., 0, 1], m[..., 0, 0])
        return np.stack([flex, abd, twist], axis=-1)

    def bone_direction_angles(self, directions: np.ndarray, joints=slice(None)) -> np.ndarray:
        """Flexion and abduction (..., n, 2) that turn each joint's rest bone onto a unit
        direction (..., n, 3) given in the joint's parent-posed frame (twist left at 0).

        `joints`: which of the 15 joints (0-based, MANO order 1..15) the n directions are
        for; all 15 by default.
        """
        d = np.einsum("jck,...jc->...jk", self.bases[joints], directions)  # joint basis
        abd = np.arcsin(np.clip(-d[..., 0], -1.0, 1.0))
        flex = np.arctan2(d[..., 1], -d[..., 2])
        return np.stack([flex, abd], axis=-1)

    def __post_init__(self) -> None:
        # Right-handed joint bases [flex, abd, -bone] as columns (rotations), (15, 3, 3).
        self.bases = np.asarray(self.frames, np.float64) * np.array([1.0, 1.0, -1.0])
        self.bases_t = np.swapaxes(self.bases, -1, -2)

    def angles_to_axis_angle(self, angles: np.ndarray) -> np.ndarray:
        """Anatomical angles (..., 15, 3) -> axis-angle (..., 15, 3) (`angles_to_rotmats`)."""
        r = self.angles_to_rotmats(angles)
        return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(r.shape[:-1])

    def sample_angles(self, rng: np.random.Generator) -> np.ndarray:
        """One pose as anatomical angles (15, 3), radians, inside the limits."""
        lo, hi = self.limits[..., 0], self.limits[..., 1]
        mode = rng.choice(3, p=np.asarray(self.mode_probs) / sum(self.mode_probs))
        if mode == 0:  # uniform, with the DIP following the PIP as tendons couple them
            ang = rng.uniform(lo, hi)
            for base in (1, 4, 7, 10):  # joints 2/3 of each finger (0-based: pip, dip)
                ang[base + 1, 0] = np.clip(
                    0.66 * ang[base, 0] + rng.normal(0, 0.15), lo[base + 1, 0], hi[base + 1, 0]
                )
        elif mode == 1:  # grasp: one closure per finger, the thumb opposing
            closure = np.clip(rng.uniform(0.1, 1.0) + rng.normal(0, 0.12, 5), 0, 1)
            ang = np.zeros((15, 3))
            for k in range(5):  # index, middle, pinky, ring, thumb blocks of 3
                c = closure[k]
                ang[3 * k : 3 * k + 3, 0] = lo[3 * k : 3 * k + 3, 0] * 0.2 + c * (
                    hi[3 * k : 3 * k + 3, 0] * 0.85
                )
            ang[12, 1] = rng.uniform(0.2, 0.9) * hi[12, 1]  # thumb CMC abducts to oppose
            ang += rng.normal(0, 0.06, ang.shape)
        else:  # open hand
            ang = rng.normal(0, 0.08, (15, 3))
            centre = np.zeros((15, 3)) if self.neutral is None else self.neutral
            ang += centre
            # spread together, by the abduction ranges' upper halves about the centre
            ang[:, 1] += rng.uniform(-0.5, 0.5) * (hi[:, 1] - centre[:, 1])
        return np.clip(ang, lo, hi)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One hand pose as axis-angle (15, 3), MANO joint order."""
        return self.angles_to_axis_angle(self.sample_angles(rng))


def sample_betas(rng: np.random.Generator, scale: float = 1.0, clip: float = 3.0) -> np.ndarray:
    """Shape (10,) from the asset's unit-variance shape space, clipped to +-clip sigma."""
    return np.clip(rng.normal(0.0, scale, NUM_BETAS), -clip, clip)


# Egocentric view: the camera (OpenCV: x right, y down, z forward) behind the hand, fingers
# pointing up and away in the image, back of the hand towards the camera (palm +y -> +z).
# (A matrix, made a Rotation when used: scipy's Rotation at import time trips over a
# blocked torch module, see tests/test_no_torch.py.)
_EGO_BASE = np.stack([[0.0, -0.8, 0.6], [0.0, 0.6, 0.8], [-1.0, 0.0, 0.0]], axis=1)


def sample_global_orient(rng: np.random.Generator, egocentric_prob: float = 0.35) -> np.ndarray:
    """Global rotation (3,) axis-angle of the hand in the camera frame.

    Uniform over SO(3), or with `egocentric_prob` an egocentric view (dorsum to camera,
    fingers up) perturbed by up to ~35 degrees and rolled in the image plane.
    """
    if rng.random() >= egocentric_prob:
        return Rotation.random(random_state=rng).as_rotvec()
    perturb = Rotation.from_rotvec(rng.normal(0.0, 0.35, 3))
    roll = Rotation.from_rotvec([0.0, 0.0, rng.uniform(-0.8, 0.8)])
    return (roll * Rotation.from_matrix(_EGO_BASE) * perturb).as_rotvec()
