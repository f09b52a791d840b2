"""The fit on kinematic held-out hands: 3D accuracy from noisy keypoints, hand length, speed.

Hands are drawn from the pose and shape prior (`handtex.pose_prior`: poses, betas, global
rotations) at random places and depths in front of HaMeR's full-image camera of a 640 x 480
photo (the service's camera), posed by the numpy hand layer; no rendering. The fit
(`handtex.fit.HandFitter`, the service's) sees what the front end would give:
- 2D keypoints with Gaussian noise of `--sigma-2d` x the hand box's longer side plus, on a
  share `--outliers` of keypoints, a second Gaussian of `--outlier-sigma` x the box (on the
  18 annotated real hands of ../shared/realhands-dev the landmark network's error has a
  median of 0.050 of the box, per-axis robust sigma 0.041 / 0.034, and 17% of its
  keypoints are more than 0.1 of the box off: the defaults are that model);
- metric world landmarks, hand-centred, with `--sigma-3d` metres of noise per axis (an
  assumption: MediaPipe's world landmarks show PA-MPJPE 12.2 mm on a real test set with 3D
  truth, read here as independent per-axis noise).
Reports PA-MPJPE and PA-MPVPE (handtex.pose_metrics, mm), the share of hands whose
wrist-to-middle-tip length is within 10% of the truth, the same for the initialisation
start alone (the service's keypoint regressor by default, or `init_from_landmarks`), and
the fit's milliseconds. Writes bench/results/fit.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
WIDTH, HEIGHT = 640, 480
log = logging.getLogger("bench.fit")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=int, default=1000, help="held-out hands")
    parser.add_argument("--seed", type=int, default=123, help="seed of the held-out hands")
    parser.add_argument("--sigma-2d", type=float, default=0.035, help="2D noise / box side")
    parser.add_argument("--outliers", type=float, default=0.10, help="share of outliers")
    parser.add_argument(
        "--outlier-sigma", type=float, default=0.12, help="outliers' extra 2D noise / box side"
    )
    parser.add_argument(
        "--sigma-3d", type=float, default=0.007, help="world-landmark noise per axis, metres"
    )
    parser.add_argument(
        "--start",
        choices=["keypoint_regressor", "landmarks"],
        default="keypoint_regressor",
        help="the fit's start: the service's keypoint regressor "
        "(--model-dir/keypoint_regressor.onnx) or the landmarks alone",
    )
    parser.add_argument("--model-dir", type=Path, default=Path("models"))
    parser.add_argument("--output", default="fit", help="results file stem")


def held_out_hand(rng: np.random.Generator, asset, prior, k: np.ndarray):
    """One hand from the prior, placed in front of the camera `k`.

    Returns:
        vertices (V, 3), keypoints (21, 3) camera frame, keypoints_2d (21, 2) pixels.
    """
    from handtex.fit import project
    from handtex.hand_layer import axis_angle_to_matrix, forward
    from handtex.pose_prior import sample_betas, sample_global_orient

    out = forward(
        asset,
        axis_angle_to_matrix(sample_global_orient(rng)),
        prior.angles_to_rotmats(prior.sample_angles(rng)),
        sample_betas(rng),
    )
    focal = k[0, 0]
    depth = rng.uniform(2.5, 8.0)  # a 100-350 px hand at HaMeR's long focal
    shift = rng.uniform(-0.25, 0.25, 2) * np.array([WIDTH, HEIGHT]) * depth / focal
    t = np.array([shift[0], shift[1], depth])
    keypoints = out.keypoints + t
    return out.vertices + t, keypoints, project(keypoints, k)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from tqdm import tqdm

    from bench.machine import load_average
    from handtex.assets import load_asset
    from handtex.camera import CROP_SIZE, FOCAL_LENGTH, full_image_focal, intrinsics
    from handtex.fit import HandFitter
    from handtex.hand_layer import forward
    from handtex.pose_metrics import pa_mpjpe

    asset = load_asset()
    fitter = HandFitter(asset)
    pipeline = None
    if args.start == "keypoint_regressor":  # the service's own start, through its pipeline
        from handtex.runtime.models import load_models
        from handtex.runtime.pipeline import Pipeline

        pipeline = Pipeline(load_models(args.model_dir))
        if pipeline.models.keypoint_session is None:
            raise SystemExit(
                f"{args.model_dir}/keypoint_regressor.onnx not found "
                "(--model-dir, or --start landmarks)"
            )
    focal = float(full_image_focal(np.array([WIDTH, HEIGHT], float), FOCAL_LENGTH, CROP_SIZE))
    k = intrinsics(focal, (WIDTH / 2, HEIGHT / 2))
    rng = np.random.default_rng(args.seed)
    rows = {
        "pa_mpjpe": [],
        "pa_mpvpe": [],
        "length_ok": [],
        "init_pa_mpjpe": [],
        "init_length_ok": [],
        "ms": [],
        "residual_box": [],
    }

    def length(kp: np.ndarray) -> float:
        return float(np.linalg.norm(kp[12] - kp[0]))  # wrist to middle fingertip

    for _ in tqdm(range(args.count), desc="fit"):
        verts, kp, kp2d = held_out_hand(rng, asset, fitter.prior, k)
        box = float(np.ptp(kp2d, axis=0).max())
        noise = rng.normal(0.0, args.sigma_2d * box, (21, 2))
        wild = rng.random(21) < args.outliers
        noise[wild] += rng.normal(0.0, args.outlier_sigma * box, (int(wild.sum()), 2))
        world = kp - kp.mean(0) + rng.normal(0.0, args.sigma_3d, (21, 3))
        init = None
        if pipeline is not None:
            seen = SimpleNamespace(keypoints=kp2d + noise, world_landmarks=world)
            init = pipeline.keypoint_init(seen, "right", (WIDTH, HEIGHT), focal)
        fit = fitter.fit(kp2d + noise, k, world=world, init=init, box_side=box)
        rows["pa_mpjpe"].append(1000 * pa_mpjpe(fit.keypoints[None], kp[None])[0])
        rows["pa_mpvpe"].append(1000 * pa_mpjpe(fit.vertices[None], verts[None])[0])
        rows["length_ok"].append(abs(length(fit.keypoints) - length(kp)) < 0.1 * length(kp))
        rows["ms"].append(fit.ms)
        rows["residual_box"].append(fit.residual_box_after)
        init = init or fitter.init_from_landmarks(world, kp2d + noise, k)
        init_kp = (
            forward(asset, init.global_orient, init.hand_pose, init.betas, skin=False).keypoints
            + init.translation
        )
        rows["init_pa_mpjpe"].append(1000 * pa_mpjpe(init_kp[None], kp[None])[0])
        rows["init_length_ok"].append(abs(length(init_kp) - length(kp)) < 0.1 * length(kp))
    a = {key: np.asarray(v, np.float64) for key, v in rows.items()}
    report = {
        "what": __doc__.strip().splitlines()[0],
        "command": f"python -m bench fit --count {args.count} --seed {args.seed} --start "
        f"{args.start}",
        "start": args.start,
        "noise": {
            "sigma_2d_box": args.sigma_2d,
            "outliers": args.outliers,
            "outlier_sigma_box": args.outlier_sigma,
            "sigma_3d_m": args.sigma_3d,
        },
        "hands": args.count,
        "camera": {"size": [WIDTH, HEIGHT], "focal": focal},
        "fit": {
            "pa_mpjpe_mm": _stats(a["pa_mpjpe"]),
            "pa_mpvpe_mm": _stats(a["pa_mpvpe"]),
            "length_within_10pct": round(float(a["length_ok"].mean()), 4),
            "residual_box_median": round(float(np.median(a["residual_box"])), 4),
            "ms": _stats(a["ms"]),
        },
        "start_alone": {
            "pa_mpjpe_mm": _stats(a["init_pa_mpjpe"]),
            "length_within_10pct": round(float(a["init_length_ok"].mean()), 4),
        },
        "machine": {"cores": os.cpu_count(), "loadavg_1_5_15": load_average()},
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(json.dumps(report, indent=1))
    (RESULTS / f"{args.output}.md").write_text(markdown(report))
    log.info("wrote %s", RESULTS / f"{args.output}.md")
    return 0


def _stats(x: np.ndarray) -> dict[str, float]:
    return {
        "mean": round(float(x.mean()), 3),
        "p50": round(float(np.median(x)), 3),
        "p90": round(float(np.percentile(x, 90)), 3),
    }


def markdown(r: dict) -> str:
    n, f, i = r["noise"], r["fit"], r["start_alone"]
    return "\n".join(
        [
            "# The fit on kinematic held-out hands (generated by `python -m bench fit`)",
            "",
            f"Command: `{r['command']}`; {r['hands']} hands from the prior; noise: 2D "
            f"{n['sigma_2d_box']} x box (+{n['outliers']:.0%} outliers at {n['outlier_sigma_box']}"
            f" x box), world landmarks {1000 * n['sigma_3d_m']:.0f} mm per axis. Machine: "
            f"{r['machine']['cores']} cores, load {r['machine']['loadavg_1_5_15']}.",
            "",
            "| | PA-MPJPE mm (mean / p50 / p90) | PA-MPVPE mm (mean) | length within 10% |",
            "|---|---|---|---|",
            f"| fit (the service's) | {f['pa_mpjpe_mm']['mean']} / {f['pa_mpjpe_mm']['p50']} / "
            f"{f['pa_mpjpe_mm']['p90']} | {f['pa_mpvpe_mm']['mean']} | "
            f"{f['length_within_10pct']:.1%} |",
            f"| its start alone ({r['start']}) | {i['pa_mpjpe_mm']['mean']} / "
            f"{i['pa_mpjpe_mm']['p50']} / {i['pa_mpjpe_mm']['p90']} | | "
            f"{i['length_within_10pct']:.1%} |",
            "",
            f"Fit: {f['ms']['p50']} ms p50 ({f['ms']['p90']} p90); 2D residual after it, median "
            f"{f['residual_box_median']} of the box.",
            "",
        ]
    )
