"""`python -m training.keypoints.measure`: the landmark network's errors, as noise statistics.

Two sources, each with its own truth:
- real photos in the format of `../shared/realhands-dev` (annotated 2D keypoints; research
  licence: only summary statistics leave this command, never a photo or a per-photo number);
- our renders (`training.synth`, full images with the hand box), where 3D truth exists: the
  world landmarks against the asset's keypoints, their scale, and the mean offset between
  MediaPipe's joint definitions and our asset's keypoints, per keypoint, in the hand frame
  (the asset's axes: fingers +x, palm normal +y, thumb side +z; millimetres).

2D errors are in units of the longer side of the true keypoints' box (what the regressor
normalises by), pooled by joint level (wrist, MCP/CMC, PIP, DIP, tip) because 18 hands are
too few per joint. A keypoint further than `OUTLIER` box sides off counts as an outlier;
sigma is the robust (MAD) per-axis standard deviation of the others. Writes JSON to stdout
(and `--out`): the numbers that `configs/keypoints_cpu.yaml`'s `noise` section holds.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

log = logging.getLogger("training.keypoints.measure")

OUTLIER = 0.15  # keypoint box sides
# OpenPose keypoint -> level: 0 wrist, 1 MCP (thumb CMC), 2 PIP (thumb MCP), 3 DIP (IP), 4 tip
LEVEL = np.array([0] + [1, 2, 3, 4] * 5)


def _box_side(kp: np.ndarray) -> float:
    return float(np.max(kp.max(0) - kp.min(0)))


def error_stats(err: np.ndarray) -> dict:
    """err (N, 21, 2) in box sides -> per-level sigma, outlier rate, mean offset."""
    norm = np.linalg.norm(err, axis=-1)
    out = {"levels": {}, "n_hands": int(len(err))}
    for lv in range(5):
        e = err[:, LEVEL == lv].reshape(-1, 2)
        d = norm[:, LEVEL == lv].reshape(-1)
        e, d = e[~np.isnan(d)], d[~np.isnan(d)]  # unlabelled keypoints
        inl = e[d < OUTLIER]
        mad = np.median(np.abs(inl - np.median(inl, 0)), 0) * 1.4826 if len(inl) else [np.nan] * 2
        out["levels"][str(lv)] = {
            "sigma": round(float(np.mean(mad)), 4),
            "outlier_rate": round(float((d >= OUTLIER).mean()), 4),
            "median_error": round(float(np.median(d)), 4),
            "n": int(d.size),
        }
    norm = norm[~np.isnan(norm)]
    out["median_error"] = round(float(np.median(norm)), 4)
    out["pck@0.10_of_keypoint_box"] = round(float((norm < 0.10).mean()), 4)
    return out


def ray_rotation(centre: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking the optical axis +z onto the ray to `centre`."""
    from scipy.spatial.transform import Rotation

    d = centre / np.linalg.norm(centre)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s = np.linalg.norm(axis)
    return Rotation.from_rotvec(axis / max(s, 1e-12) * np.arctan2(s, d[2])).as_matrix()


def world_rotation(world: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of the best rotation R with world ~ s R truth (both centred)."""
    from scipy.spatial.transform import Rotation

    w, t = world - world.mean(0), truth - truth.mean(0)
    u, _, vt = np.linalg.svd(w.T @ t)
    d = np.sign(np.linalg.det(u @ vt))
    return Rotation.from_matrix(u @ np.diag([1.0, 1.0, d]) @ vt).as_rotvec()


def measure_real(root: Path, frontend) -> dict:
    from handtex.runtime.real_photos import annotated, load_index, read_photo

    entries = annotated(load_index(root))
    errs, presence = [], []
    for e in tqdm(entries, desc="real"):
        gt = np.asarray(e["keypoints_2d"], np.float64)
        hand = frontend.landmarks_in_box(read_photo(e["path"]), np.asarray(e["bbox"], float))
        ok = gt[:, 2] > 0.5
        err = (hand.keypoints - gt[:, :2]) / _box_side(gt[ok, :2])
        err[~ok] = np.nan
        errs.append(err)
        presence.append(hand.presence)
    stats = error_stats(np.stack(errs))  # unlabelled keypoints are NaN, left out
    stats["presence_quantiles_10_50_90"] = [
        round(float(q), 4) for q in np.quantile(presence, [0.1, 0.5, 0.9])
    ]
    return stats


def measure_renders(count: int, seed: int, frontend) -> dict:
    from scipy.spatial.transform import Rotation

    from handtex.pose_metrics import procrustes_align
    from training.synth.engine import SynthConfig, SyntheticHands

    ds = SyntheticHands(SynthConfig(count=count, occluder_prob=0.0), seed=seed)
    errs, worlds, truths, rots, presence = [], [], [], [], []
    for i in tqdm(range(count), desc="renders"):
        full = ds.full_image(i)
        scene = ds._draw_scene(ds.rng(i))  # the same draws full_image made: the pose
        hand = frontend.landmarks_in_box(full.image, full.bbox, side="right")
        kp = full.keypoints_2d.astype(np.float64)
        errs.append((hand.keypoints - kp) / _box_side(kp))
        worlds.append(hand.world_landmarks)
        truths.append(full.keypoints_3d.astype(np.float64))
        rots.append(Rotation.from_rotvec(scene.global_orient).as_matrix())
        presence.append(hand.presence)
    err, world, truth, rot = map(np.stack, (errs, worlds, truths, rots))
    norm = np.linalg.norm(err, axis=-1)
    good = (np.median(norm, 1) < 0.05) & (np.asarray(presence) > 0.5)
    out = {
        "renders": count,
        "all": error_stats(err),
        "good_hands": int(good.sum()),
        "good_rule": "median 2D error < 0.05 box and presence > 0.5",
    }
    if good.sum() < 3:
        return out
    w, t, r = world[good], truth[good], rot[good]
    # MediaPipe sees a crop: its world landmarks are closer to the frame of a camera turned
    # to look along the ray to the hand than to the photo's camera (measured both ways)
    rays = np.stack([ray_rotation(c) for c in t.mean(1)])
    rv_cam = np.stack([world_rotation(a, b) for a, b in zip(w, t, strict=True)])
    t_ray = np.einsum("nji,nkj->nki", rays, t - t.mean(1, keepdims=True))
    rv_ray = np.stack([world_rotation(a, b) for a, b in zip(w, t_ray, strict=True)])
    deg = lambda v: np.degrees(np.linalg.norm(v, axis=-1))  # noqa: E731
    out["world_rotation_deg"] = {
        "camera_frame_median_angle": round(float(np.median(deg(rv_cam))), 1),
        "ray_frame_median_angle": round(float(np.median(deg(rv_ray))), 1),
        "ray_frame_mean_rotvec": np.round(np.degrees(rv_ray.mean(0)), 1).tolist(),
        "ray_frame_rotvec_std": np.round(np.degrees(rv_ray.std(0)), 1).tolist(),
        "ray_angle_median": round(
            float(np.median(deg(np.stack([Rotation.from_matrix(m).as_rotvec() for m in rays])))), 1
        ),
    }
    t = t - t.mean(1, keepdims=True)
    w = w - w.mean(1, keepdims=True)
    aligned = procrustes_align(w, t)
    resid = aligned - t  # camera frame; into the hand frame: R^T
    resid_hand = np.einsum("nji,nkj->nki", r, resid)
    offset = np.median(resid_hand, 0) * 1000.0
    spread = lambda x: np.sqrt((x**2).sum((1, 2)))  # noqa: E731
    scale = spread(w) / spread(t)
    centred = resid_hand * 1000.0 - offset
    out.update(
        {
            "good_2d": error_stats(err[good]),
            "world_pa_mpjpe_mm": round(float(np.linalg.norm(resid, axis=-1).mean() * 1000), 2),
            "world_pa_mpjpe_after_offset_mm": round(
                float(np.linalg.norm(centred, axis=-1).mean()), 2
            ),
            "world_sigma_mm_per_axis": round(float(np.median(np.abs(centred)) * 1.4826), 2),
            "world_scale_ratio_quantiles_10_50_90": [
                round(float(q), 3) for q in np.quantile(scale, [0.1, 0.5, 0.9])
            ],
            "world_scale_log_std": round(float(np.std(np.log(scale))), 3),
            "definition_offset_mm_hand_frame": np.round(offset, 1).tolist(),
            "definition_offset_norm_mm": np.round(np.linalg.norm(offset, axis=-1), 1).tolist(),
        }
    )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m training.keypoints.measure",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--root",
        type=Path,
        default=Path("../shared/realhands-dev"),
        help="annotated real photos (INDEX.json); skipped when absent",
    )
    p.add_argument("--renders", type=int, default=120, help="synthetic full images")
    p.add_argument("--seed", type=int, default=4242)
    p.add_argument("--model-dir", type=Path, default=Path("models"))
    p.add_argument("--out", type=Path, help="also write the JSON here")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    from handtex.frontend.pipeline import HandFrontEnd
    from handtex.runtime.models import load_models

    models = load_models(args.model_dir)
    frontend = HandFrontEnd(models.frontend.palm, models.frontend.landmarks)
    report = {"command": "python -m training.keypoints.measure " + " ".join(argv or sys.argv[1:])}
    if (args.root / "INDEX.json").is_file():
        report["real"] = measure_real(args.root, frontend)
    if args.renders:
        report["renders"] = measure_renders(args.renders, args.seed, frontend)
    text = json.dumps(report, indent=1)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    sys.stdout.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
