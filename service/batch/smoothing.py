"""Temporal smoothing of a tracked hand: the One Euro filter on keypoints and on mesh
parameters (rotations filtered on SO(3)), and its use on a fit's result.

Why One Euro (Casiez, Roussel and Vogel, CHI 2012) and not a Kalman filter or a window: it
is causal (no look-ahead, so no added latency beyond the filter's own lag; a frame's output
is final when the frame is), it has two knobs with a meaning (`min_cutoff`: how still a
still hand is; `beta`: how fast the cutoff rises with speed, i.e. how little a moving hand
lags), and it needs no motion model or noise covariances, which a hand's fingers do not
have. MediaPipe smooths its hand landmarks with the same filter. A low-pass whose cutoff
adapts to speed: per element, `cutoff = min_cutoff + beta * |speed|`, exponential smoothing
with `alpha = 1 / (1 + 1 / (2 pi cutoff dt))`; the speed is itself smoothed at `d_cutoff`.

Speeds are measured in units that make the knobs scale-free: keypoints in hand-box sides per
second (a hand close to the camera jitters by more pixels), world landmarks in hand lengths
per second. The mesh's parameters share one weight (`EuroGain`, why there); its rotations
are blended along the geodesic (R_prev exp(alpha log(R_prev^T R))), which stays a rotation
and has no wrap-around at pi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from handtex.assets import HandAsset
from handtex.fit import FitResult, HandParams, project
from handtex.hand_layer import axis_angle_to_matrix, forward, matrix_to_axis_angle
from handtex.mirror import mirror_points
from handtex.pose_prior import PosePrior

HAND_LENGTH_M = 0.19  # wrist to middle fingertip of an adult hand: the translation's unit


@dataclass(frozen=True)
class EuroSettings:
    """One Euro knobs (module docstring). min_cutoff, d_cutoff in Hz; beta in Hz per unit of
    speed (box sides or hand lengths per second).

    Defaults from a sweep: (1, 20) keeps a third of the jitter for a lag of 3 % of the box
    side (figures: bench/results/measured_defaults.md).
    """

    min_cutoff: float = 1.0
    beta: float = 20.0
    d_cutoff: float = 1.0


def smoothing_factor(dt: float, cutoff: np.ndarray | float) -> np.ndarray | float:
    """Exponential smoothing weight of a first-order low-pass at `cutoff` Hz, step `dt` s."""
    return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * np.asarray(cutoff) * dt))


class OneEuroFilter:
    """One Euro filter over an array of any fixed shape (each element filtered alone)."""

    def __init__(self, settings: EuroSettings | None = None):
        self.settings = settings or EuroSettings()
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t = 0.0

    def reset(self) -> None:
        self._x = self._dx = None

    def __call__(self, x: np.ndarray, t: float, unit: float = 1.0) -> np.ndarray:
        """The filtered value of `x` (any shape) at time `t` seconds; `unit` divides speeds."""
        x = np.asarray(x, np.float64)
        if self._x is None or self._x.shape != x.shape or t <= self._t:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), t
            return x.copy()
        s = self.settings
        dt = t - self._t
        speed = (x - self._x) / dt
        a_d = smoothing_factor(dt, s.d_cutoff)
        self._dx = a_d * speed + (1.0 - a_d) * self._dx
        cutoff = s.min_cutoff + s.beta * np.abs(self._dx) / max(unit, 1e-12)
        a = smoothing_factor(dt, cutoff)
        self._x = a * x + (1.0 - a) * self._x
        self._t = t
        return self._x.copy()


class EuroGain:
    """One Euro's adaptive weight for a whole group of signals that must move together.

    Filtering each parameter of a fit on its own breaks what ties them: the fit trades depth
    against size and one finger angle against another, and parameters filtered at different
    rates pose a hand that no longer projects onto its keypoints (the mesh's keypoints then
    jitter more than unfiltered: bench/results/measured_defaults.md). So the mesh's
    parameters share one weight, from one speed (the hand's keypoints, in box sides per
    second): the output is a blend of successive fits, each consistent with its frame.
    """

    def __init__(self, settings: EuroSettings | None = None):
        self.settings = settings or EuroSettings()
        self._speed = 0.0
        self._t: float | None = None

    def reset(self) -> None:
        self._speed, self._t = 0.0, None

    def __call__(self, speed: float, t: float) -> float:
        """The weight of the new value at time `t` given the raw `speed` (units / s); 1.0 on
        the first call (the filter starts at its first value)."""
        if self._t is None or t <= self._t:
            self._t, self._speed = t, 0.0
            return 1.0
        s = self.settings
        dt = t - self._t
        a_d = smoothing_factor(dt, s.d_cutoff)
        self._speed = a_d * speed + (1.0 - a_d) * self._speed
        self._t = t
        return float(smoothing_factor(dt, s.min_cutoff + s.beta * self._speed))


def blend_rotations(previous: np.ndarray, current: np.ndarray, weight: float) -> np.ndarray:
    """(..., 3, 3) rotations `weight` of the way from `previous` to `current` (geodesic)."""
    step = matrix_to_axis_angle(np.swapaxes(previous, -1, -2) @ current)
    return previous @ axis_angle_to_matrix(weight * step)


@dataclass(frozen=True)
class SmoothingSettings:
    """Knobs. keypoints: the landmark network's 2D keypoints (speed in box sides per second)
    and world landmarks (hand lengths per second), each element on its own, as MediaPipe
    does; mesh: the fit's parameters, one shared weight (`EuroGain`) from the speed of the
    fitted hand's 2D keypoints (box sides per second)."""

    keypoints: EuroSettings = EuroSettings()
    mesh: EuroSettings = EuroSettings()


@dataclass
class _MeshState:
    orient: np.ndarray  # (3, 3) right-hand frame
    angles: np.ndarray  # (15, 3)
    betas: np.ndarray  # (10,)
    translation: np.ndarray  # (3,)
    keypoints_2d: np.ndarray  # (21, 2) the last raw fit's, for its speed


class HandSmoother:
    """The filters of one tracked hand: its front-end keypoints, and its fitted mesh."""

    def __init__(
        self, asset: HandAsset, prior: PosePrior, settings: SmoothingSettings | None = None
    ):
        self.asset, self.prior = asset, prior
        s = self.settings = settings or SmoothingSettings()
        self.keypoints = OneEuroFilter(s.keypoints)
        self.world = OneEuroFilter(s.keypoints)
        self.gain = EuroGain(s.mesh)
        self._mesh: _MeshState | None = None
        self._side: str | None = None
        self._t = 0.0

    def smooth_keypoints(
        self, keypoints: np.ndarray, world: np.ndarray, t: float, box_side: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(21, 2) pixels and (21, 3) metres at time t -> their filtered values."""
        return (self.keypoints(keypoints, t, box_side), self.world(world, t, HAND_LENGTH_M))

    def smooth_fit(self, fitted: FitResult, t: float, k: np.ndarray) -> FitResult:
        """A fit's result with its parameters filtered and the mesh posed again from them.

        Filtered in the right hand's frame (a left hand is mirrored in and out, as the fit
        does), where the anatomical angles are defined. A change of side restarts the filter.
        """
        if fitted.params is None:
            return fitted
        left = fitted.side == "left"
        right = fitted.params.mirrored() if left else fitted.params
        kp2d = np.asarray(fitted.keypoints_2d, np.float64)
        if fitted.side != self._side or self._mesh is None or t <= self._t:
            self.gain.reset()
            self._side = fitted.side
        box = float(np.max(kp2d.max(0) - kp2d.min(0)))
        last = self._mesh
        speed = (
            0.0
            if last is None or t <= self._t
            else float(
                np.linalg.norm(kp2d - last.keypoints_2d, axis=-1).mean()
                / max(box, 1.0)
                / (t - self._t)
            )
        )
        a = self.gain(speed, t)
        if a >= 1.0 or last is None:
            state = _MeshState(
                right.global_orient,
                np.asarray(fitted.angles, np.float64),
                right.betas,
                right.translation,
                kp2d,
            )
        else:
            state = _MeshState(
                blend_rotations(last.orient, right.global_orient, a),
                last.angles + a * (fitted.angles - last.angles),
                last.betas + a * (right.betas - last.betas),
                last.translation + a * (right.translation - last.translation),
                kp2d,
            )
        self._mesh, self._t = state, t
        hand_pose = self.prior.angles_to_rotmats(state.angles)
        params = HandParams(state.orient, hand_pose, state.betas, state.translation)
        out = forward(self.asset, state.orient, hand_pose, state.betas)
        verts, kps = out.vertices + state.translation, out.keypoints + state.translation
        if left:
            params, verts, kps = params.mirrored(), mirror_points(verts), mirror_points(kps)
        return replace(
            fitted,
            global_orient=matrix_to_axis_angle(params.global_orient),
            global_orient_rotmat=params.global_orient,
            hand_pose=matrix_to_axis_angle(params.hand_pose),
            hand_pose_rotmat=params.hand_pose,
            angles=state.angles,
            betas=params.betas,
            translation=params.translation,
            vertices=verts,
            keypoints=kps,
            keypoints_2d=project(kps, k),
            params=params,
        )
