"""What the fit corrects in the landmark network's readings before it fits (numpy only).

Two corrections, both learned on renders of our synthetic engine (never on real photos;
`python -m training.keypoints.fit_correction` writes them to `models/fit_correction.npz`):

- joint-definition offsets (21, 3) metres: where the landmark network puts each keypoint
  against our asset's, in the posed frame of the keypoint's bone
  (`handtex.fit.keypoint_bone_frames`); `handtex.fit.HandFitter` moves the model's
  keypoints by them before matching the 2D keypoints and world landmarks;
- a linear correction of the world landmarks' systematic 3D errors (their scale, the palm's
  shape, the depth of bent fingers): world landmarks (21, 3) are turned into the palm
  frame of the rest hand (Kabsch of the wrist and four MCPs), corrected there by
  w + [w, 1] @ A (A (64, 63), ridge regression on renders against the true keypoints on our
  asset's definitions), and turned back. A right-hand map: a left hand's landmarks are
  mirrored (x -> -x) before and after.

`fuse_world_landmarks` combines the world landmarks of the several crops the front end reads
per hand (rotations, mirror: `handtex.frontend.pipeline.Hand.crop_world`) into one: each
crop's centred landmarks rotated onto the most present one's (Kabsch), averaged with their
presences as weights. The crops disagree mostly by their rotation (the network reads the
hand's 3D orientation less well than its shape), so the shape is averaged after it.

`blend_screen_depth` is the depth order from the 2D evidence: the landmark network reads
each keypoint's depth twice, in its metric world landmarks and as the relative depth z of
its image landmarks (`handtex.frontend.landmarks`). The second, in metres through the ratio
of the two readings' spreads across the image, is the better depth on renders, and its
errors are only partly shared with the world's (correlation 0.63), so their mean is better
still (`bench/results/fit.md`, thirteenth session). A correction with `screen_depth` set
blends it into every crop before fusing, and was learned on landmarks blended so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handtex.fit import kabsch
from handtex.mirror import mirror_points

FILE_NAME = "fit_correction.npz"
PALM_KEYPOINTS = (0, 5, 9, 13, 17)  # wrist and the four finger MCPs: the rigid palm
MIN_PRESENCE = 0.5  # crops less sure than this that they hold a hand are not fused


def fuse_world_landmarks(
    crop_world: np.ndarray, crop_presence: np.ndarray, min_presence: float = MIN_PRESENCE
) -> np.ndarray:
    """One hand's world landmarks (21, 3), centred, from its crops' (C, 21, 3).

    Every crop's centred landmarks are rotated onto the most present crop's (Kabsch over all
    21 points) and averaged, weighted by presence; crops below `min_presence` are left out
    unless none is above it (then the most present alone is returned).
    """
    world = np.asarray(crop_world, np.float64).reshape(-1, 21, 3)
    presence = np.asarray(crop_presence, np.float64).reshape(-1)
    world = world - world.mean(1, keepdims=True)
    best = int(np.argmax(presence))
    keep = np.flatnonzero(presence >= min_presence)
    if len(keep) < 2:
        return world[best]
    ref = world[best]
    aligned = np.stack([w @ kabsch(w, ref).T for w in world[keep]])
    return np.average(aligned, axis=0, weights=presence[keep])


def blend_screen_depth(world: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """World landmarks (..., 21, 3), centred, with each depth the mean of their own and the
    image landmarks' (..., 21, 3): x, y pixels, z relative depth at the pixels' scale. The
    image depth goes into metres by the ratio of the two readings' RMS spreads in x, y (on
    renders that scale meets the true depth within 3%: a least-squares factor of 0.975)."""
    w = np.asarray(world, np.float64)
    w = w - w.mean(-2, keepdims=True)
    lm = np.asarray(landmarks, np.float64)
    lm = lm - lm.mean(-2, keepdims=True)
    spread_w = np.sqrt((w[..., :2] ** 2).sum((-2, -1)))
    spread_lm = np.maximum(np.sqrt((lm[..., :2] ** 2).sum((-2, -1))), 1e-9)
    out = w.copy()
    out[..., 2] = 0.5 * (w[..., 2] + lm[..., 2] * (spread_w / spread_lm)[..., None])
    return out


def palm_frame(world: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Rotation R (3, 3) taking the palm template (5, 3) onto `world`'s palm: world @ R is
    the landmarks (21, 3) in the template's frame."""
    return kabsch(template, world[list(PALM_KEYPOINTS)])


@dataclass(frozen=True)
class FitCorrection:
    """Learned corrections (see the module docstring).

    definition_offsets: (21, 3) metres, bone frames. world_matrix: (64, 63) the linear
    correction in the palm frame (the last row is the bias), or None. palm_template: (5, 3)
    the palm frame's points (the rest hand's wrist and MCPs, centred). screen_depth: whether
    the world landmarks' depth is blended with the image landmarks' (`blend_screen_depth`)
    before fusing and correcting; a file without it predates the blend (False). info:
    provenance (data, seeds, command, figures).
    """

    definition_offsets: np.ndarray | None = None
    world_matrix: np.ndarray | None = None
    palm_template: np.ndarray | None = None
    screen_depth: bool = False
    info: dict = field(default_factory=dict)

    def fused_world(
        self,
        world: np.ndarray | None = None,
        landmarks: np.ndarray | None = None,
        *,
        crop_world: np.ndarray | None = None,
        crop_landmarks: np.ndarray | None = None,
        crop_presence: np.ndarray | None = None,
    ) -> np.ndarray:
        """A hand's world landmarks (21, 3), centred, as the correction takes them: its
        crops' (C, 21, 3) fused when it has them (`fuse_world_landmarks`), else its final
        crop's `world` (21, 3); with `screen_depth`, each blended with its image landmarks
        first (`landmarks` (21, 3), `crop_landmarks` (C, 21, 3); skipped where absent)."""
        if crop_world is not None and crop_presence is not None:
            if self.screen_depth and crop_landmarks is not None:
                crop_world = blend_screen_depth(crop_world, crop_landmarks)
            return fuse_world_landmarks(crop_world, crop_presence)
        if world is None:
            raise ValueError("fused_world: give the hand's world landmarks or its crops'")
        if self.screen_depth and landmarks is not None:
            return blend_screen_depth(world, landmarks)
        w = np.asarray(world, np.float64).reshape(21, 3)
        return w - w.mean(0)

    def correct_world(self, world: np.ndarray, side: str = "right") -> np.ndarray:
        """World landmarks (21, 3) metres (any centre) -> corrected, centred (21, 3); the
        landmarks, centred, when there is no world correction."""
        w = np.asarray(world, np.float64).reshape(21, 3)
        w = w - w.mean(0)
        if self.world_matrix is None:
            return w
        if side == "left":
            w = mirror_points(w)
        rot = palm_frame(w, self.palm_template)
        canon = (w @ rot).reshape(-1)
        fixed = (canon + np.append(canon, 1.0) @ self.world_matrix).reshape(21, 3) @ rot.T
        fixed = fixed - fixed.mean(0)
        return mirror_points(fixed) if side == "left" else fixed

    def save(self, path: str | Path) -> None:
        arrays = {
            k: v
            for k, v in (
                ("definition_offsets", self.definition_offsets),
                ("world_matrix", self.world_matrix),
                ("palm_template", self.palm_template),
            )
            if v is not None
        }
        np.savez(
            path,
            **arrays,
            screen_depth=np.asarray(self.screen_depth),
            info=np.asarray(json.dumps(self.info)),
        )

    @classmethod
    def load(cls, path: str | Path) -> FitCorrection:
        with np.load(path) as z:
            flags = ("info", "screen_depth")
            arrays = {k: z[k].astype(np.float64) for k in z.files if k not in flags}
            info = json.loads(str(z["info"])) if "info" in z.files else {}
            screen_depth = bool(z["screen_depth"]) if "screen_depth" in z.files else False
        return cls(**arrays, screen_depth=screen_depth, info=info)


def load_fit_correction(model_dir: str | Path, asset_sha256: str | None = None) -> FitCorrection:
    """`model_dir/fit_correction.npz`, or no correction when the folder has none. A file made
    for another hand asset (its info's `asset_sha256`) is refused: its offsets and palm frame
    belong to that asset's joints."""
    path = Path(model_dir) / FILE_NAME
    if not path.is_file():
        return FitCorrection()
    correction = FitCorrection.load(path)
    made_for = correction.info.get("asset_sha256")
    if asset_sha256 is not None and made_for not in (None, asset_sha256):
        raise ValueError(f"{path} was made for hand asset {made_for}, not {asset_sha256}")
    return correction


def agreement_weights(
    crop_landmarks: np.ndarray,
    crop_presence: np.ndarray,
    box_side: float,
    scale: float = 0.03,
    min_presence: float = MIN_PRESENCE,
) -> np.ndarray:
    """(21,) 2D keypoint weights from how well the hand's crops agree on each keypoint:
    1 / (1 + (spread / (scale * box_side))^2), spread the presence-weighted RMS distance of
    the crops' keypoints (C, 21, 2+) to their mean; ones with fewer than two present crops.
    (Measured as a lever of the fit, bench/results/fit.md; not the service's default.)"""
    pts = np.asarray(crop_landmarks, np.float64)[..., :2]
    presence = np.asarray(crop_presence, np.float64).reshape(-1)
    keep = presence >= min_presence
    if keep.sum() < 2:
        return np.ones(pts.shape[1])
    pts, w = pts[keep], presence[keep]
    mean = np.average(pts, axis=0, weights=w)
    spread = np.sqrt(np.average(((pts - mean) ** 2).sum(-1), axis=0, weights=w))
    return 1.0 / (1.0 + (spread / (scale * max(box_side, 1.0))) ** 2)
