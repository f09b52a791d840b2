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
second (a hand close to the camera jitters by more pixels), translations in hand lengths per
second, angles in radians per second. Rotations (global orientation) are filtered in the
tangent space of the previous output: the step is log(R_prev^T R), shrunk by alpha, and
applied as R_prev exp(alpha step), which stays a rotation and has no wrap-around at pi.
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
    speed (box sides, hand lengths or radians per second)."""

    min_cutoff: float = 1.0
    beta: float = 5.0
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


class RotationEuroFilter:
    """One Euro filter on rotations (N, 3, 3), in the tangent space of its last output."""

    def __init__(self, settings: EuroSettings | None = None):
        self.settings = settings or EuroSettings()
        self._r: np.ndarray | None = None
        self._w = np.zeros(0)
        self._t = 0.0

    def __call__(self, rotmats: np.ndarray, t: float) -> np.ndarray:
        r = np.asarray(rotmats, np.float64)
        if self._r is None or self._r.shape != r.shape or t <= self._t:
            self._r, self._w, self._t = r.copy(), np.zeros((*r.shape[:-2], 3)), t
            return r.copy()
        s = self.settings
        dt = t - self._t
        step = matrix_to_axis_angle(np.swapaxes(self._r, -1, -2) @ r)  # (..., 3) radians
        a_d = smoothing_factor(dt, s.d_cutoff)
        self._w = a_d * step / dt + (1.0 - a_d) * self._w
        speed = np.linalg.norm(self._w, axis=-1, keepdims=True)
        a = smoothing_factor(dt, s.min_cutoff + s.beta * speed)
        self._r = self._r @ axis_angle_to_matrix(a * step)
        self._t = t
        return self._r.copy()


@dataclass(frozen=True)
class SmoothingSettings:
    """Knobs per signal. keypoints: the landmark network's 2D keypoints (box sides) and world
    landmarks (hand lengths); translation (hand lengths); rotation: global orientation
    (radians); angles: the 45 anatomical finger angles (radians); betas: shape, nearly
    constant for one person, so only slow changes pass."""

    keypoints: EuroSettings = EuroSettings(min_cutoff=1.0, beta=5.0)
    translation: EuroSettings = EuroSettings(min_cutoff=1.0, beta=5.0)
    rotation: EuroSettings = EuroSettings(min_cutoff=1.0, beta=2.0)
    angles: EuroSettings = EuroSettings(min_cutoff=1.5, beta=1.0)
    betas: EuroSettings = EuroSettings(min_cutoff=0.2, beta=0.0)


class HandSmoother:
    """The filters of one tracked hand: its front-end keypoints, and its fitted mesh."""

    def __init__(self, asset: HandAsset, prior: PosePrior,
                 settings: SmoothingSettings | None = None):  # fmt: skip
        self.asset, self.prior = asset, prior
        s = self.settings = settings or SmoothingSettings()
        self.keypoints = OneEuroFilter(s.keypoints)
        self.world = OneEuroFilter(s.keypoints)
        self.translation = OneEuroFilter(s.translation)
        self.rotation = RotationEuroFilter(s.rotation)
        self.angles = OneEuroFilter(s.angles)
        self.betas = OneEuroFilter(s.betas)
        self._side: str | None = None

    def smooth_keypoints(self, keypoints: np.ndarray, world: np.ndarray, t: float,
                         box_side: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """(21, 2) pixels and (21, 3) metres at time t -> their filtered values."""
        return (self.keypoints(keypoints, t, box_side),
                self.world(world, t, HAND_LENGTH_M))  # fmt: skip

    def smooth_fit(self, fitted: FitResult, t: float, k: np.ndarray) -> FitResult:
        """A fit's result with its parameters filtered and the mesh posed again from them.

        Filtered in the right hand's frame (a left hand is mirrored in and out, as the fit
        does), where the anatomical angles are defined. A change of side restarts the filters.
        """
        if fitted.params is None:
            return fitted
        left = fitted.side == "left"
        if fitted.side != self._side:
            for f in (self.translation, self.angles, self.betas):
                f.reset()
            self.rotation = RotationEuroFilter(self.settings.rotation)
            self._side = fitted.side
        right = fitted.params.mirrored() if left else fitted.params
        orient = self.rotation(right.global_orient[None], t)[0]
        angles = self.angles(fitted.angles, t)
        betas = self.betas(right.betas, t)
        translation = self.translation(right.translation, t, HAND_LENGTH_M)
        hand_pose = self.prior.angles_to_rotmats(angles)
        params = HandParams(orient, hand_pose, betas, translation)
        out = forward(self.asset, orient, hand_pose, betas)
        verts, kps = out.vertices + translation, out.keypoints + translation
        if left:
            params, verts, kps = params.mirrored(), mirror_points(verts), mirror_points(kps)
        return replace(
            fitted, global_orient=matrix_to_axis_angle(params.global_orient),
            global_orient_rotmat=params.global_orient,
            hand_pose=matrix_to_axis_angle(params.hand_pose), hand_pose_rotmat=params.hand_pose,
            angles=angles, betas=params.betas, translation=params.translation, vertices=verts,
            keypoints=kps, keypoints_2d=project(kps, k), params=params,
        )  # fmt: skip
