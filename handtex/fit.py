"""Fit the hand to 2D keypoints (and metric 3D landmarks): a few Levenberg-Marquardt steps.

The unknowns are the camera translation t (3, metres), the global orientation (a rotation,
updated by left increments exp(w) R), the 15 finger joints as anatomical angles (flexion,
abduction, twist; `handtex.pose_prior`) kept inside the prior's joint limits, and the 10
betas. The energy, in the camera frame of a full-image pinhole camera K (OpenCV, metres,
pixel centres at +0.5; the service's K: `handtex.camera.intrinsics(focal, principal)`):

    sum_k w_k rho_2d(|pi(K, X_k + t) - u_k| / (sigma_2d * box))          2D keypoints
  + lambda_3d sum_k rho_3d(|(X_k - mean X) - (W_k - mean W)| / sigma_3d)  3D landmarks
  + lambda_pose sum ((angle - 0) / half-range)^2 + lambda_shape |betas|^2  the prior

X: the model's 21 keypoints (OpenPose order) posed in the camera's axes, u: the given 2D
keypoints, w: their confidences (0 ignores a keypoint), box: the hand box's longer side in
pixels, W: MediaPipe's world landmarks (metric, hand-centred, in the image's axes = the
camera's axes). rho is Cauchy's robust loss, c^2 log(1 + s^2 / c^2). Why the prior is
the joint limits (hard bounds) plus a weak Gaussian ridge rather than a PCA of prior
samples: the prior's sampler is a hand-made mixture (uniform, grasp, open), not a density
of real hands; a PCA of its samples would encode the sampler's modes. Limits are the part
of the prior that is anatomical, and the ridge only decides what the evidence leaves open
(twist mostly, whose ranges are a few degrees).

The Jacobian is analytic (`handtex.fit_jacobian`) for an asset without pose correctives
(the embedded hand), else by forward differences, all 61 perturbations in one batched call
of the numpy hand layer's keypoint-only path (`handtex.hand_layer.forward(skin=False)`); the
robust loss enters the Gauss-Newton steps as iteratively reweighted least squares, and a
step is kept only when the true robust energy drops (LM damping otherwise).

Left hands compose with the service as the regressor does: the service mirrors a left
hand into a right one (x -> -x, `handtex.mirror`). `fit(..., side="left")` takes and
returns everything in the photo's own frame (left-hand mesh, un-mirrored rotations, as
`handtex.runtime.pipeline.Reconstruction` holds them) and mirrors inside: keypoints about the
principal point (u -> 2 cx - u, the camera-frame reflection x -> -x), world landmarks
x -> -x, the init's rotations M R M and translation x -> -x.

MediaPipe's joints are defined a little apart from our asset's (mostly at the palm: its wrist
is distal of ours, its MCPs proximal). `HandFitter(definition_offsets=...)` moves the model's
keypoints by per-keypoint offsets in the posed frame of each keypoint's bone
(`keypoint_bone_frames`) before they meet the landmarks, so a bent finger carries its
knuckle's offset along; the service's offsets are learned on renders
(`handtex.fit_correction`). A single offset in the hand's frame made real photos worse
(bench/results/measured_defaults.md); the bone-frame ones help (bench/results/fit.md).
FitResult.keypoints stay on our asset's definitions (the mesh's joints);
FitResult.keypoints_2d are the moved keypoints' pixels, the ones that met the landmarks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from handtex.assets import HandAsset
from handtex.fit_jacobian import KeypointJacobian, keypoint_frames
from handtex.hand_layer import axis_angle_to_matrix, forward, joint_levels, matrix_to_axis_angle
from handtex.mirror import mirror_points, mirror_rotmat
from handtex.pose_prior import PosePrior
from handtex.skeleton import MANO_TO_OPENPOSE, NUM_BETAS

# OpenPose keypoints of the palm (wrist and the four finger MCPs): rigid enough for Kabsch.
PALM_KEYPOINTS = (0, 5, 9, 13, 17)
NUM_PARAMS = 3 + 3 + 45 + NUM_BETAS
BETA_LIMIT = 3.0  # the shape space is unit-variance; the fit stays within +-3 sigma
MIN_DEPTH = 0.02  # metres; the fit keeps the wrist at least this far in front of the camera
# The OpenPose keypoint of each MANO joint (its child keypoint is the next one: OpenPose
# lists each finger's chain in order, ending at the tip).
_JOINT_KEYPOINTS = np.argsort(MANO_TO_OPENPOSE)[:16]  # MANO joint j -> keypoint index


def keypoint_bone_frames(parents: np.ndarray) -> np.ndarray:
    """(21,) per OpenPose keypoint, the MANO joint whose posed frame carries its definition
    offset: the bone that ends at the keypoint (a joint's parent; a fingertip's last finger
    joint), the wrist's own frame for the wrist. A keypoint's offset moves with that bone,
    so a bent finger carries its knuckle's offset along.

    Args:
        parents: (16,) the asset's MANO parents (-1 for the wrist).
    """
    parents = np.asarray(parents, np.int64)
    last = {int(p): j for j, p in enumerate(parents) if p >= 0}  # parent -> its child
    frames = np.empty(21, np.int64)
    for kp, j in enumerate(MANO_TO_OPENPOSE):
        if j < 16:
            frames[kp] = max(int(parents[j]), 0)
        else:  # a fingertip: the chain's last joint (the one without a child)
            chain = int(MANO_TO_OPENPOSE[kp - 1])
            while chain in last:
                chain = last[chain]
            frames[kp] = chain
    return frames


@dataclass(frozen=True)
class FitSettings:
    """Weights and scales of the energy (see the module docstring) and the solver's budget.

    sigma_2d: 2D noise as a fraction of the box side; robust_2d: Cauchy's c in sigmas.
    sigma_3d: 3D landmark noise, metres; robust_3d: its c; world_weight: lambda_3d.
    pose_prior_weight, shape_prior_weight: lambda_pose, lambda_shape.
    max_iterations: LM iterations; tolerance: stop when the energy drops by less (relative);
    initial_damping: LM's lambda at the first step (x 1/5 after a kept step, x 5 after a
    rejected one).
    Why pose_prior_weight 0.2 and 16 iterations (were 0.5 and 8): with the learned
    corrections (`handtex.fit_correction`) the landmarks and the model agree better, so the
    prior may step back, and the residual still falls after 8 steps; chosen among a few
    settings (bench/results/fit.md, levers). A looser robust loss (c = 6) follows real
    landmarks closer but takes in the outliers: kinematic PA-MPJPE 5.3 mm against 4.8.
    Why tolerance 1e-4 (was 1e-5): half the real photos' fits ran all 16 iterations for
    drops too small to move a keypoint; at 1e-4 the fit takes a third less time with the
    same kinematic error and bench real's PCK within 0.003 (bench/results/fit_tolerance.md).
    Why tolerance 1e-3 and initial_damping 3e-2 (were 1e-4 and 1e-3; issue 25): at 1e-3 a
    third of the first LM steps were rejected (too long) and the last iterations moved no
    keypoint; chosen on a kinematic held-out set no bench reports (1000 hands, seed 777):
    PA-MPJPE 4.93 mm against 4.99, 9.8 ms per fit against 24.7 on that run's loaded
    machine (1e-3 / 1e-2: 4.94 mm, 9.7 ms; 1e-3 / 1e-3: 4.95 mm, 13.0 ms).
    Why robust_2d 4 (was 3): on 200 renders of a seed no bench measures (3000041) the fit's
    2D keypoints scored PCK@0.10 0.730 at 3 against the landmarks' own 0.734; 4 gives 0.737
    and PA-MPJPE 11.82 mm (11.85 at 3), 5 gives 0.741 but the kinematic held-out's 5.10 mm
    (over its 5 mm bar; 4.92 at 4, 4.77 at 3). Issue 24's notes, bench/results/fit.md.
    The joint bounds are the prior's limits: widening them by 5 or 10 degrees changed the
    renders' PCK@0.10 by +0.002 / +0.001 (not taken).
    pose_neutral: what the bounds are ranges about, `PosePrior.from_asset`'s neutral ("rest",
    the asset's curled rest pose, or "straight"); the prior's ridge stays centred on the rest
    pose either way. Why "straight" (was "rest"): about the rest pose, a straight index
    finger, ring finger or thumb was out of the fit's reach. The straight bounds are lower in
    3D on renders of either prior; with the corrections learned on straight-finger renders
    (the renders MediaPipe reads most like photos) bench real's mesh PCK@0.10 is 0.882
    against 0.871 (bench/results/fit.md, eleventh session).
    """

    sigma_2d: float = 0.01
    robust_2d: float = 4.0
    sigma_3d: float = 0.006
    robust_3d: float = 3.0
    world_weight: float = 2.0
    pose_prior_weight: float = 0.2
    shape_prior_weight: float = 0.2
    max_iterations: int = 16
    tolerance: float = 1e-3
    initial_damping: float = 3e-2
    fd_step: float = 1e-6
    pose_neutral: str = "straight"


@dataclass
class HandParams:
    """A hand in the camera frame of one side: rotations as matrices, translation in metres.

    global_orient (3, 3); hand_pose (15, 3, 3), MANO order; betas (10,); translation (3,)
    added to the model-frame hand (wrist at the origin). Axis-angle is accepted on input.
    """

    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        go = np.asarray(self.global_orient, np.float64)
        hp = np.asarray(self.hand_pose, np.float64)
        self.global_orient = go.reshape(3, 3) if go.size == 9 else axis_angle_to_matrix(go)
        self.hand_pose = (
            hp.reshape(15, 3, 3) if hp.size == 135 else axis_angle_to_matrix(hp.reshape(15, 3))
        )
        self.betas = np.asarray(self.betas, np.float64).reshape(NUM_BETAS)
        self.translation = np.asarray(self.translation, np.float64).reshape(3)

    def mirrored(self) -> HandParams:
        """The same hand reflected x -> -x (left <-> right)."""
        return HandParams(
            mirror_rotmat(self.global_orient),
            mirror_rotmat(self.hand_pose),
            self.betas.copy(),
            mirror_points(self.translation),
        )


@dataclass
class FitResult:
    """The fitted hand, in the photo's own frame for `side` (left: the mirrored mesh).

    global_orient (3,) axis-angle and global_orient_rotmat (3, 3); hand_pose (15, 3)
    axis-angle and hand_pose_rotmat (15, 3, 3); angles (15, 3) anatomical (flex, abd,
    twist) radians of the right hand fitted; betas (10,); translation (3,); vertices (V, 3)
    and keypoints (21, 3) in the camera frame, on our asset's joint definitions;
    landmark_keypoints (21, 3) the same moved onto the landmark network's definitions
    (`HandFitter.offsets`; equal to keypoints without offsets) and keypoints_2d (21, 2)
    their pixels, which is what the fit matched to the given 2D keypoints.
    residual_px_before/after: the confidence-weighted mean 2D distance (pixels) between
    the model's and the given keypoints; residual_box_*: the same / box side.
    iterations: LM iterations run; ms: wall time of `fit`; side: "right" or "left".
    """

    global_orient: np.ndarray
    global_orient_rotmat: np.ndarray
    hand_pose: np.ndarray
    hand_pose_rotmat: np.ndarray
    angles: np.ndarray
    betas: np.ndarray
    translation: np.ndarray
    vertices: np.ndarray
    keypoints: np.ndarray
    keypoints_2d: np.ndarray
    landmark_keypoints: np.ndarray
    residual_px_before: float
    residual_px_after: float
    residual_box_before: float
    residual_box_after: float
    iterations: int
    ms: float
    side: str = "right"
    params: HandParams | None = field(default=None, repr=False)


def project(points: np.ndarray, k: np.ndarray, min_depth: float | None = None) -> np.ndarray:
    """Camera-frame points (..., N, 3) -> pixels (..., N, 2) through intrinsics K (3, 3);
    depths below `min_depth` count as `min_depth` (the fit's steps may cross the camera)."""
    z = points[..., 2:3] if min_depth is None else np.maximum(points[..., 2:3], min_depth)
    return np.stack([k[0, 0] * points[..., 0], k[1, 1] * points[..., 1]], -1) / z + k[:2, 2]


def hand_keypoints_2d(
    asset: HandAsset, params: HandParams, k: np.ndarray, side: str = "right"
) -> np.ndarray:
    """(21, 2) pixels: the keypoints of `params`, a hand in the photo's frame for `side` (a
    left hand's are the right-hand model of the mirrored parameters, mirrored back), e.g. a
    fit's start."""
    right = params.mirrored() if side == "left" else params
    kps = (
        forward(asset, right.global_orient, right.hand_pose, right.betas, skin=False).keypoints
        + right.translation
    )
    return project(mirror_points(kps) if side == "left" else kps, k)


def kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation R (3, 3) minimising |R (s - mean s) - (t - mean t)|^2 over points (N, 3)."""
    s = source - source.mean(0)
    t = target - target.mean(0)
    u, _, vt = np.linalg.svd(t.T @ s)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def solve_translation(
    model: np.ndarray, keypoints_2d: np.ndarray, k: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """Translation t (3,) placing model points (N, 3) (camera axes) on pixels (N, 2).

    The pinhole equations fx (X + tx) = (u - cx)(Z + tz) (and the same in y) are linear in
    t: weighted linear least squares, exact for exact keypoints.
    """
    du = keypoints_2d - k[:2, 2]
    sw = np.sqrt(np.repeat(weights, 2))
    a = np.zeros((2 * len(model), 3))
    a[0::2, 0], a[1::2, 1] = k[0, 0], k[1, 1]
    a[0::2, 2], a[1::2, 2] = -du[:, 0], -du[:, 1]
    b = np.empty(2 * len(model))
    b[0::2] = du[:, 0] * model[:, 2] - k[0, 0] * model[:, 0]
    b[1::2] = du[:, 1] * model[:, 2] - k[1, 1] * model[:, 1]
    t = np.linalg.lstsq(a * sw[:, None], b * sw, rcond=None)[0]
    if t[2] + model[0, 2] < MIN_DEPTH:  # degenerate: from the keypoints' spread instead
        spread2d = np.sqrt(
            np.average(
                ((keypoints_2d - np.average(keypoints_2d, 0, weights)) ** 2).sum(1), weights=weights
            )
        )
        spread3d = np.sqrt(((model[:, :2] - model[:, :2].mean(0)) ** 2).sum(1).mean())
        tz = k[0, 0] * spread3d / max(spread2d, 1e-6)
        centre = np.average(keypoints_2d, 0, weights)
        t = np.array([*((centre - k[:2, 2]) * tz / np.diag(k)[:2] - model[:, :2].mean(0)), tz])
    return t


class HandFitter:
    """Fits one asset's hand; holds the prior and the energy's constants."""

    def __init__(
        self,
        asset: HandAsset,
        settings: FitSettings | None = None,
        definition_offsets: np.ndarray | None = None,
    ):
        """`definition_offsets`: (21, 3) metres, where the landmark network puts each
        keypoint against our asset's, in the posed frame of the keypoint's bone
        (`keypoint_bone_frames`); the fit matches the asset's keypoints moved by them to the
        given 2D keypoints and world landmarks. None: no offset."""
        self.asset = asset
        self.settings = settings or FitSettings()
        self.offsets = (
            None
            if definition_offsets is None
            else np.asarray(definition_offsets, np.float64).reshape(21, 3)
        )
        self.bone_frames = keypoint_bone_frames(asset.parents)
        self.prior = PosePrior.from_asset(asset, neutral=self.settings.pose_neutral)
        # The analytic Jacobian where it is exact (no pose correctives, each keypoint on one
        # bone: `handtex.fit_jacobian`), else forward differences.
        frames = keypoint_frames(asset, self.bone_frames)
        self.keypoint_jacobian = (
            KeypointJacobian(asset, self.prior, frames)
            if asset.posedirs is None and frames is not None
            else None
        )
        lo, hi = self.prior.limits[..., 0], self.prior.limits[..., 1]
        self.angle_lo, self.angle_hi = lo.reshape(-1), hi.reshape(-1)
        self.angle_sigma = (hi - lo).reshape(-1) / 2.0
        big = np.full(6, np.inf)
        self.lower = np.concatenate([-big, self.angle_lo, np.full(NUM_BETAS, -BETA_LIMIT)])
        self.upper = np.concatenate([big, self.angle_hi, np.full(NUM_BETAS, BETA_LIMIT)])

    def moved_keypoints(self, keypoints: np.ndarray, transforms: np.ndarray) -> np.ndarray:
        """The asset's keypoints (..., 21, 3) moved onto the landmark network's definitions
        by the offsets in their bones' posed frames (transforms (..., 16, 4, 4), the hand
        layer's); unchanged without offsets."""
        if self.offsets is None:
            return keypoints
        rot = transforms[..., self.bone_frames, :3, :3]  # (..., 21, 3, 3)
        return keypoints + np.einsum("...kij,kj->...ki", rot, self.offsets)

    # -- initialisation ------------------------------------------------------------------
    def init_from_landmarks(
        self,
        world: np.ndarray,
        keypoints_2d: np.ndarray,
        k: np.ndarray,
        weights: np.ndarray | None = None,
        side: str = "right",
    ) -> HandParams:
        """A regressor-free start from MediaPipe's outputs, in the photo's frame for `side`.

        Global orientation: Kabsch of the world landmarks' palm points (wrist, four MCPs)
        onto the rest hand's; fingers: bone-direction IK down each chain (flexion and
        abduction that turn each rest bone onto the landmarks' bone, within the limits,
        twist 0); translation: linear least squares of the 2D keypoints (`solve_translation`).

        Args:
            world: (21, 3) metric landmarks, hand-centred, camera axes. keypoints_2d:
                (21, 2) pixels. k: (3, 3) intrinsics. weights: (21,) confidences.
        """
        world, kp2d, k, weights = self._inputs(world, keypoints_2d, k, weights, side)
        params = self._init_right(world, kp2d, k, weights)
        return params.mirrored() if side == "left" else params

    def _init_right(self, world, kp2d, k, weights) -> HandParams:
        betas = np.zeros(NUM_BETAS)
        rest = forward(self.asset, np.eye(3), np.zeros((15, 3)), betas, skin=False)
        r = kabsch(rest.keypoints[list(PALM_KEYPOINTS)], world[list(PALM_KEYPOINTS)])
        angles = np.zeros((15, 3))
        rot = np.empty((16, 3, 3))  # posed joint frames, down the tree a level at a time
        rot[0] = r
        lo, hi = self.prior.limits[..., 0], self.prior.limits[..., 1]
        for ids, par in joint_levels(tuple(int(p) for p in self.asset.parents)):
            kp = _JOINT_KEYPOINTS[ids]
            d = world[kp + 1] - world[kp]
            d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
            d_local = np.einsum("jcr,jc->jr", rot[par], d)  # parent^T d
            angles[ids - 1, :2] = self.prior.bone_direction_angles(d_local, ids - 1)
            angles[ids - 1] = np.clip(angles[ids - 1], lo[ids - 1], hi[ids - 1])
            rot[ids] = rot[par] @ self.prior.angles_to_rotmats(angles)[ids - 1]
        hand_pose = self.prior.angles_to_rotmats(angles)
        posed = forward(self.asset, r, hand_pose, betas, skin=False).keypoints
        t = solve_translation(posed, kp2d, k, weights)
        return HandParams(r, hand_pose, betas, t)

    # -- the fit -------------------------------------------------------------------------
    def fit(
        self,
        keypoints_2d: np.ndarray,
        k: np.ndarray,
        weights: np.ndarray | None = None,
        world: np.ndarray | None = None,
        init: HandParams | None = None,
        side: str = "right",
        box_side: float | None = None,
    ) -> FitResult:
        """LM on translation, global orientation, finger angles and betas.

        Args:
            keypoints_2d: (21, 2) pixels, OpenPose order, in the photo.
            k: (3, 3) intrinsics of the full-image camera.
            weights: (21,) per-keypoint confidences (default ones; 0 ignores a keypoint).
            world: optional (21, 3) metric world landmarks (hand-centred, camera axes).
            init: start (e.g. the regressor's output), in the photo's frame for `side`;
                default `init_from_landmarks` (needs `world`).
            side: "right" or "left" (see the module docstring).
            box_side: the hand box's longer side, pixels (default: the keypoints' box).
        """
        start = time.perf_counter()
        if side not in ("right", "left"):
            raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
        world_r, kp2d, k, weights = self._inputs(world, keypoints_2d, k, weights, side)
        if init is None:
            if world_r is None:
                raise ValueError("fit: give `init` (e.g. the regressor's) or `world` landmarks")
            init_r = self._init_right(world_r, kp2d, k, weights)
        else:
            init_r = init.mirrored() if side == "left" else init
        if box_side is None:
            seen = kp2d[weights > 0] if (weights > 0).any() else kp2d
            box_side = float(np.max(seen.max(0) - seen.min(0)))
        box_side = max(float(box_side), 1.0)
        problem = _Problem(self, kp2d, k, weights, world_r, box_side, init_r.global_orient)
        x = np.concatenate(
            [
                init_r.translation,
                np.zeros(3),
                self.prior.rotmats_to_angles(init_r.hand_pose).reshape(-1),
                init_r.betas,
            ]
        )
        x = np.clip(x, self.lower, self.upper)
        x, iterations, before, after = problem.solve(x)
        params = problem.params(x)
        out = forward(self.asset, params.global_orient, params.hand_pose, params.betas)
        verts = out.vertices + params.translation
        kps = out.keypoints + params.translation
        moved = self.moved_keypoints(out.keypoints, out.transforms) + params.translation
        if side == "left":
            params, verts, kps = params.mirrored(), mirror_points(verts), mirror_points(kps)
            moved = mirror_points(moved)
        ms = 1000.0 * (time.perf_counter() - start)
        return FitResult(
            global_orient=matrix_to_axis_angle(params.global_orient),
            global_orient_rotmat=params.global_orient,
            hand_pose=matrix_to_axis_angle(params.hand_pose),
            hand_pose_rotmat=params.hand_pose,
            angles=x[6:51].reshape(15, 3),
            betas=params.betas,
            translation=params.translation,
            vertices=verts,
            keypoints=kps,
            keypoints_2d=project(moved, k),
            landmark_keypoints=moved,
            residual_px_before=before,
            residual_px_after=after,
            residual_box_before=before / box_side,
            residual_box_after=after / box_side,
            iterations=iterations,
            ms=ms,
            side=side,
            params=params,
        )

    def _inputs(self, world, keypoints_2d, k, weights, side):
        """Inputs as float64, mirrored into right-hand space for a left hand."""
        kp2d = np.asarray(keypoints_2d, np.float64).reshape(21, 2).copy()
        k = np.asarray(k, np.float64).reshape(3, 3)
        weights = np.ones(21) if weights is None else np.asarray(weights, np.float64).reshape(21)
        weights = np.clip(np.nan_to_num(weights), 0.0, None)
        world = None if world is None else np.asarray(world, np.float64).reshape(21, 3)
        if side == "left":
            kp2d[:, 0] = 2.0 * k[0, 2] - kp2d[:, 0]
            world = None if world is None else mirror_points(world)
        return world, kp2d, k, weights


@dataclass
class _Errors:
    """One `_Problem.errors` evaluation of B parameter vectors: the data errors in sigmas,
    2D e2d (B, 21, 2) and 3D e3d (B, 21, 3) or None; the prior residuals (B, 55); and the
    geometry behind them, which the analytic Jacobian reuses: the moved keypoints (B, 21, 3)
    before translation, the joints' transforms (B, 16, 4, 4) and posed positions (B, 16, 3)."""

    e2d: np.ndarray
    e3d: np.ndarray | None
    prior: np.ndarray
    keypoints: np.ndarray
    transforms: np.ndarray
    joints: np.ndarray


class _Problem:
    """One fit's energy over x = [t (3), w (3), angles (45), betas (10)] (right hand)."""

    def __init__(self, fitter: HandFitter, kp2d, k, weights, world, box_side, rot_ref):
        self.f = fitter
        self.s = fitter.settings
        self.kp2d, self.k, self.w = kp2d, k, weights
        self.world = None if world is None else world - world.mean(0)
        self.scale_2d = self.s.sigma_2d * box_side
        self.rot_ref = rot_ref.copy()
        # The prior's rows of the Jacobian: linear in the angles and betas, so constant.
        self.prior_jacobian = np.zeros((55, NUM_PARAMS))
        self.prior_jacobian[np.arange(45), 6 + np.arange(45)] = (
            np.sqrt(self.s.pose_prior_weight) / fitter.angle_sigma
        )
        self.prior_jacobian[45 + np.arange(NUM_BETAS), 51 + np.arange(NUM_BETAS)] = np.sqrt(
            self.s.shape_prior_weight
        )

    def params(self, x: np.ndarray) -> HandParams:
        go = axis_angle_to_matrix(x[3:6]) @ self.rot_ref
        return HandParams(go, self.f.prior.angles_to_rotmats(x[6:51].reshape(15, 3)), x[51:], x[:3])

    def errors(self, xs: np.ndarray) -> _Errors:
        """The data errors and prior residuals of a batch of parameter vectors (B, 61)."""
        go = axis_angle_to_matrix(xs[:, 3:6]) @ self.rot_ref
        hp = self.f.prior.angles_to_rotmats(xs[:, 6:51].reshape(-1, 15, 3))
        out = forward(self.f.asset, go, hp, xs[:, 51:], skin=False)
        kp = self.f.moved_keypoints(out.keypoints, out.transforms)
        cam = kp + xs[:, None, :3]
        e2d = (project(cam, self.k, min_depth=1e-6) - self.kp2d) / self.scale_2d
        e3d = None
        if self.world is not None:
            e3d = (kp - kp.mean(1, keepdims=True) - self.world) / self.s.sigma_3d
        prior = np.concatenate(
            [
                np.sqrt(self.s.pose_prior_weight) * xs[:, 6:51] / self.f.angle_sigma,
                np.sqrt(self.s.shape_prior_weight) * xs[:, 51:],
            ],
            axis=1,
        )
        return _Errors(e2d, e3d, prior, kp, out.transforms, out.joints)

    def energy(self, errs: _Errors) -> np.ndarray:
        """Robust energy (B,)."""
        c2 = self.s.robust_2d**2
        out = (self.w * c2 * np.log1p((errs.e2d**2).sum(-1) / c2)).sum(-1)
        if errs.e3d is not None:
            c3 = self.s.robust_3d**2
            out = out + self.s.world_weight * (c3 * np.log1p((errs.e3d**2).sum(-1) / c3)).sum(-1)
        return out + (errs.prior**2).sum(-1)

    def weighted_residuals(self, errs: _Errors, irls2d, irls3d) -> np.ndarray:
        """(B, M) residuals whose squares the Gauss-Newton model sums (IRLS weights fixed)."""
        e2d, e3d = errs.e2d, errs.e3d
        parts = [(e2d * np.sqrt(self.w * irls2d)[:, None]).reshape(e2d.shape[0], -1)]
        if e3d is not None:
            parts.append(
                (e3d * np.sqrt(self.s.world_weight * irls3d)[:, None]).reshape(e3d.shape[0], -1)
            )
        parts.append(errs.prior)
        return np.concatenate(parts, axis=1)

    def jacobian(self, x: np.ndarray, errs: _Errors, irls2d, irls3d) -> np.ndarray:
        """(M, P) d(weighted residuals)/dx at x (w = 0; `errs` its `errors`), IRLS weights
        fixed: analytic (`handtex.fit_jacobian`) where it applies, else by forward
        differences (`jacobian_fd`)."""
        kj = self.f.keypoint_jacobian
        if kj is None:
            return self.jacobian_fd(x, irls2d, irls3d)
        s = self.s
        kp = errs.keypoints[0]
        d_kp = np.zeros((21, 3, NUM_PARAMS))
        d_kp[..., 3:] = kj(
            errs.transforms[0, :, :3, :3], errs.joints[0], kp, x[6:51].reshape(15, 3)
        )
        d_cam = d_kp.copy()
        d_cam[..., :3] += np.eye(3)
        cam = kp + x[:3]
        z = np.maximum(cam[:, 2], 1e-6)
        dz = (cam[:, 2] > 1e-6)[:, None] * d_cam[:, 2]  # (21, P): none where the depth is held
        d2d = np.empty((21, 2, NUM_PARAMS))
        for c in range(2):
            d2d[:, c] = self.k[c, c] * (d_cam[:, c] / z[:, None] - (cam[:, c] / z**2)[:, None] * dz)
        d2d *= (np.sqrt(self.w * irls2d) / self.scale_2d)[:, None, None]
        parts = [d2d.reshape(42, NUM_PARAMS)]
        if self.world is not None:
            d3d = d_kp - d_kp.mean(0)
            d3d *= (np.sqrt(s.world_weight * irls3d) / s.sigma_3d)[:, None, None]
            parts.append(d3d.reshape(63, NUM_PARAMS))
        parts.append(self.prior_jacobian)
        return np.concatenate(parts, axis=0)

    def jacobian_fd(self, x: np.ndarray, irls2d, irls3d) -> np.ndarray:
        """(M, P) the same by forward differences: all 61 perturbations in one batched call."""
        xs = np.repeat(x[None], NUM_PARAMS + 1, axis=0)
        xs[1:] += np.eye(NUM_PARAMS) * self.s.fd_step
        res = self.weighted_residuals(self.errors(xs), irls2d, irls3d)
        return (res[1:] - res[0]).T / self.s.fd_step

    def solve(self, x: np.ndarray) -> tuple[np.ndarray, int, float, float]:
        """LM from x -> (x, iterations, residual_px at the start, residual_px at the end)."""
        s = self.s
        lower, upper = self.f.lower.copy(), self.f.upper.copy()
        lam = s.initial_damping
        errs = self.errors(x[None])
        before = self.residual_px(errs)
        cost = float(self.energy(errs)[0])
        iterations = 0
        while iterations < s.max_iterations:
            iterations += 1
            e2d, e3d = errs.e2d, errs.e3d
            irls2d = 1.0 / (1.0 + (e2d[0] ** 2).sum(-1) / s.robust_2d**2)
            irls3d = None if e3d is None else 1.0 / (1.0 + (e3d[0] ** 2).sum(-1) / s.robust_3d**2)
            r0 = self.weighted_residuals(errs, irls2d, irls3d)[0]
            jac = self.jacobian(x, errs, irls2d, irls3d)  # (M, P)
            a = jac.T @ jac
            g = jac.T @ r0
            # Bounds (joint limits, betas): a parameter on its bound that the gradient pushes
            # outwards is held there this iteration (projected steps on it would stall LM).
            free = ~(((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0)))
            held = not free.all()
            if held:
                a, g = a[np.ix_(free, free)], g[free]
            diag = a.diagonal() + 1e-9
            on_diagonal = np.diag_indices_from(a)
            improved = False
            while lam < 1e10:
                damped = a.copy()
                damped[on_diagonal] += lam * diag
                step = np.linalg.solve(damped, -g)
                if held:  # back to all the parameters, the held ones not moving
                    step, moved = np.zeros(NUM_PARAMS), step
                    step[free] = moved
                x_new = np.clip(x + step, lower, upper)
                x_new[2] = max(x_new[2], MIN_DEPTH)
                errs_new = self.errors(x_new[None])
                cost_new = float(self.energy(errs_new)[0])
                if cost_new < cost:
                    improved = True
                    lam = max(lam / 5.0, 1e-7)
                    break
                lam *= 5.0
            if not improved:
                break
            drop = (cost - cost_new) / max(cost, 1e-12)
            x, errs, cost = x_new, errs_new, cost_new
            # Re-base the orientation so the increment stays small (w back to 0).
            self.rot_ref = axis_angle_to_matrix(x[3:6]) @ self.rot_ref
            x[3:6] = 0.0
            if drop < s.tolerance:
                break
        return x, iterations, before, self.residual_px(errs)

    def residual_px(self, errs: _Errors) -> float:
        """Confidence-weighted mean 2D distance (pixels) of the model's keypoints, from one
        parameter vector's `errors`."""
        e2d = errs.e2d[0]
        dist = np.linalg.norm(e2d, axis=-1) * self.scale_2d
        return float(np.sum(self.w * dist) / max(np.sum(self.w), 1e-12))


def fit_hand(asset: HandAsset, keypoints_2d: np.ndarray, k: np.ndarray, **kwargs) -> FitResult:
    """`HandFitter(asset).fit(...)` (builds the fitter each call; keep one to fit many)."""
    return HandFitter(asset).fit(keypoints_2d, k, **kwargs)
