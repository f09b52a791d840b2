"""Pose and mesh metrics with the field's protocols (numpy, torch-free).

- PCK (HaMeR's HInt protocol): a keypoint is correct when its 2D error is below
  `threshold x normaliser` (the normaliser is per sample: the hand box's longer
  side); only keypoints with confidence > 0.5 count; the score is the mean over
  joints of each joint's accuracy, so rare joints weigh as much as common ones.
- PA-MPJPE / PA-MPVPE (FreiHAND's protocol): mean Euclidean error after a
  similarity Procrustes alignment (scale, rotation, translation) of the prediction
  onto the ground truth, per sample.
- F@d (FreiHAND): harmonic mean of precision (predicted vertices within d of the
  ground-truth set) and recall (ground-truth vertices within d of the prediction),
  after the same alignment.
Units are whatever goes in (metres in, metres out); callers report mm.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

CONFIDENCE_THRESHOLD = 0.5


def pck(
    pred: np.ndarray,
    gt: np.ndarray,
    confidence: np.ndarray,
    normaliser: np.ndarray,
    thresholds: Sequence[float] = (0.05, 0.10, 0.15),
    select: np.ndarray | None = None,
) -> dict[float, float]:
    """Per-joint-averaged PCK at each threshold.

    Args:
        pred, gt: (N, K, 2) keypoints in pixels.
        confidence: (N, K) ground-truth confidence; keypoints at <= 0.5 are ignored.
        normaliser: (N,) length that a threshold is a fraction of (box's longer side).
        select: optional (N, K) bool restricting the keypoints (e.g. visible or occluded).
    Returns:
        {threshold: PCK in [0, 1]} (NaN when no keypoint qualifies).
    """
    dist = np.linalg.norm(pred - gt, axis=-1) / normaliser[:, None]
    valid = confidence > CONFIDENCE_THRESHOLD
    if select is not None:
        valid &= select
    counts = valid.sum(0)
    joints = counts > 0
    out = {}
    for thr in thresholds:
        correct = ((dist < thr) & valid).sum(0)
        out[thr] = float(np.mean(correct[joints] / counts[joints])) if joints.any() else np.nan
    return out


def procrustes_align(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Similarity-align each predicted point set onto its ground truth (Umeyama).

    Args:
        pred, gt: (N, P, 3).
    Returns:
        (N, P, 3) `s R pred + t` minimising the squared error to `gt`.
    """
    mu_p, mu_g = pred.mean(1, keepdims=True), gt.mean(1, keepdims=True)
    p, g = pred - mu_p, gt - mu_g
    cov = np.einsum("npi,npj->nij", g, p)  # (N, 3, 3) = sum g p^T
    u, sv, vt = np.linalg.svd(cov)
    # Reflection guard: flip the smallest axis when det(U V^T) < 0.
    d = np.sign(np.linalg.det(u @ vt))
    fix = np.ones((len(pred), 3))
    fix[:, 2] = d
    rot = u @ (fix[:, :, None] * vt)
    var_p = (p**2).sum((1, 2))
    scale = (sv * fix).sum(1) / var_p
    return scale[:, None, None] * np.einsum("nij,npj->npi", rot, p) + mu_g


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Mean per-point error (N,) of point sets (N, P, 3), no alignment."""
    return np.linalg.norm(pred - gt, axis=-1).mean(1)


def pa_mpjpe(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Procrustes-aligned mean per-point error (N,): PA-MPJPE on joints, PA-MPVPE on vertices."""
    return mpjpe(procrustes_align(pred, gt), gt)


def f_score(pred: np.ndarray, gt: np.ndarray, threshold: float, align: bool = True) -> np.ndarray:
    """FreiHAND's F-score (N,) at distance `threshold` between point sets (N, P, 3)."""
    if align:
        pred = procrustes_align(pred, gt)
    out = np.empty(len(pred))
    for i, (p, g) in enumerate(zip(pred, gt, strict=True)):
        d_pg = cKDTree(g).query(p)[0]  # each prediction to the nearest ground truth
        d_gp = cKDTree(p).query(g)[0]
        precision, recall = (d_pg < threshold).mean(), (d_gp < threshold).mean()
        out[i] = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return out
