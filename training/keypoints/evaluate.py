"""`python -m training.keypoints.evaluate`: the keypoint regressor alone (before any fitting).

1. Kinematic held-out: `--count` hands (default 1000) from the priors with the noise model
   of the checkpoint's config (the training draw's seed is never this one): PA-MPJPE of the
   21 keypoints and PA-MPVPE of the vertices (`handtex.pose_metrics`, mm), the share of hands
   whose wrist-to-middle-tip length is within 10 % of the truth, and the 2D error of the
   projected keypoints (crop camera, in keypoint-box sides). Beside them, the noisy world
   landmarks themselves against the truth (what the front end alone would give in 3D).
2. Real photos (`--root`, the format of `../shared/realhands-dev`; skipped when absent): the
   front end given each annotated box (`HandFrontEnd.landmarks_in_box`, default settings),
   the regressor on its keypoints (a hand the network calls left is mirrored in, and the
   result mirrored out), the mesh's 21 keypoints projected into the full image with HaMeR's
   full-image camera (`cam_crop_to_full`, `full_image_focal`), scored by PCK@0.05/0.10/0.15
   (`handtex.pose_metrics.pck`, normaliser: the annotated box's longer side) beside the
   landmark keypoints' own PCK. Only the aggregate figures are written.
Writes bench/results/<output>.{json,md}. Several checkpoints compare as rows
(`--compare NAME=PATH`, e.g. the 2D-only ablation).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np
import torch

RESULTS = Path(__file__).resolve().parents[2] / "bench" / "results"
THRESHOLDS = (0.05, 0.10, 0.15)
MIDDLE_TIP = 12  # OpenPose index of the middle fingertip
log = logging.getLogger("training.keypoints.evaluate")


def kinematic(model, state: dict, count: int, seed: int, data: dict | None = None) -> dict:
    from handtex.assets import load_asset
    from handtex.pose_metrics import pa_mpjpe
    from training.config import from_dict
    from training.keypoints.data import KinematicSampler
    from training.keypoints.model import crop_normalise, project_crop
    from training.stages.keypoints import DataConfig

    if data is None:
        data = (state.get("config") or {}).get("data") or {}
    sampler = KinematicSampler.from_config(from_dict(DataConfig, data), load_asset(state["asset"]))
    b = sampler.batch(np.random.default_rng(seed), count, vertices=True)
    with torch.no_grad():
        p = model(b["keypoints_2d"], b["world_landmarks"])
        out = sampler.layer(p.global_orient, p.hand_pose, p.betas)
        proj = project_crop(out.keypoints, p.cam)
        target = crop_normalise(b["keypoints_2d_clean"], p.crop_center, p.crop_size)
    kp, gt_kp = out.keypoints.double().numpy(), b["keypoints_3d"].double().numpy()
    verts, gt_verts = out.vertices.double().numpy(), b["vertices"].double().numpy()
    length = np.linalg.norm(kp[:, MIDDLE_TIP] - kp[:, 0], axis=-1)
    gt_length = np.linalg.norm(gt_kp[:, MIDDLE_TIP] - gt_kp[:, 0], axis=-1)
    ratio = length / gt_length
    # 2D error in keypoint-box sides (the crop is 2 box sides, crop units span 2 crop sides)
    err2d = (proj - target).norm(dim=-1).double().numpy()
    world = b["world_landmarks"].double().numpy()
    pa_j, pa_v = pa_mpjpe(kp, gt_kp) * 1000, pa_mpjpe(verts, gt_verts) * 1000
    return {
        "hands": count,
        "seed": seed,
        "pa_mpjpe_mm": round(float(pa_j.mean()), 2),
        "pa_mpjpe_mm_p90": round(float(np.quantile(pa_j, 0.9)), 2),
        "pa_mpvpe_mm": round(float(pa_v.mean()), 2),
        "length_within_10pct": round(float((np.abs(ratio - 1) <= 0.1).mean()), 4),
        "length_ratio_quantiles_10_50_90": [
            round(float(q), 3) for q in np.quantile(ratio, [0.1, 0.5, 0.9])
        ],
        "kp2d_error_box_sides_median": round(float(np.median(err2d)), 4),
        "world_landmarks_input_pa_mpjpe_mm": round(float(pa_mpjpe(world, gt_kp).mean() * 1000), 2),
    }


def real(model, root: Path, model_dir: Path, offset_mm: list | None = None) -> dict:
    from handtex.camera import cam_crop_to_full, full_image_focal, perspective_projection
    from handtex.frontend.pipeline import HandFrontEnd
    from handtex.mirror import mirror_keypoints_2d, mirror_points
    from handtex.pose_metrics import pck
    from handtex.runtime.models import load_models
    from handtex.runtime.real_photos import annotated, load_index, read_photo
    from training.hand import HandLayer

    models = load_models(model_dir)
    frontend = HandFrontEnd(models.frontend.palm, models.frontend.landmarks)
    layer = HandLayer()
    entries = annotated(load_index(root))
    gts, norms, lm_kp, mesh_kp, crop_kp, mp_kp, lefts = [], [], [], [], [], [], 0
    for e in entries:
        photo = read_photo(e["path"])
        h, w = photo.shape[:2]
        hand = frontend.landmarks_in_box(photo, np.asarray(e["bbox"], np.float64))
        left = hand.side == "left"
        lefts += left
        kp, world = hand.keypoints, hand.world_landmarks
        if left:
            kp, world = mirror_keypoints_2d(kp, w), mirror_points(world)
        with torch.no_grad():
            p = model(
                torch.tensor(kp[None], dtype=torch.float32),
                torch.tensor(world[None], dtype=torch.float32),
            )
            joints = layer(p.global_orient, p.hand_pose, p.betas).keypoints[0].double().numpy()
        # the same joints moved to MediaPipe's definitions (the noise model's offset)
        offset = np.asarray(offset_mm or np.zeros((21, 3))) / 1000.0
        joints_mp = joints + offset @ p.global_orient[0, 0].double().numpy().T
        size = np.array([w, h], np.float64)
        cam_t = cam_crop_to_full(
            p.cam[0].double().numpy(),
            p.crop_center[0].double().numpy(),
            float(p.crop_size[0]),
            size,
        )
        px = perspective_projection(joints + cam_t, full_image_focal(size), size / 2)
        px_mp = perspective_projection(joints_mp + cam_t, full_image_focal(size), size / 2)
        from training.keypoints.model import crop_to_image, project_crop

        with torch.no_grad():
            cpx = crop_to_image(
                project_crop(torch.tensor(joints[None], dtype=torch.float32), p.cam),
                p.crop_center,
                p.crop_size,
            )[0].numpy()
        if left:
            px, cpx = mirror_keypoints_2d(px, w), mirror_keypoints_2d(cpx, w)
            px_mp = mirror_keypoints_2d(px_mp, w)
        gts.append(np.asarray(e["keypoints_2d"], np.float64))
        norms.append(float(np.max(np.subtract(e["bbox"][2:], e["bbox"][:2]))))
        lm_kp.append(hand.keypoints)
        mesh_kp.append(px)
        crop_kp.append(cpx)
        mp_kp.append(px_mp)
    gt, norm = np.stack(gts), np.asarray(norms)

    def score(pred) -> dict:
        out = pck(np.stack(pred), gt[..., :2], gt[..., 2], norm, THRESHOLDS)
        return {f"pck@{t:.2f}": round(v, 4) for t, v in out.items()}

    ok = gt[..., 2] > 0.5
    dist = lambda a, b: np.linalg.norm(np.stack(a) - b, axis=-1) / norm[:, None]  # noqa: E731
    return {
        "hands": len(entries),
        "called_left": int(lefts),
        "landmarks": score(lm_kp),
        "mesh_full_image_camera": score(mesh_kp),
        "mesh_crop_camera": score(crop_kp),
        "mesh_with_mediapipe_offset": score(mp_kp),
        "median_error_box_sides": {
            "landmarks_vs_truth": round(float(np.median(dist(lm_kp, gt[..., :2])[ok])), 4),
            "mesh_vs_truth": round(float(np.median(dist(mesh_kp, gt[..., :2])[ok])), 4),
            "mesh_vs_landmarks": round(float(np.median(dist(mesh_kp, np.stack(lm_kp)))), 4),
        },
    }


def markdown(report: dict) -> str:
    lines = [
        "# Keypoint regressor, alone (generated by `python -m training.keypoints.evaluate`)",
        "",
        f"Command: `{report['command']}`",
        "",
        "Before any fitting (the LM fit in `handtex.fit` refines this). Issue 13's targets"
        " after fitting: PA-MPJPE <= 8 mm, PA-MPVPE <= 8 mm, length within 10 % for 90 %.",
        "",
        "## Kinematic held-out (noise model: "
        f"{report.get('data_config', 'each checkpoint config')})",
        "",
        "| model | hands | PA-MPJPE mm (p90) | PA-MPVPE mm | length within 10 % | length "
        "ratio 10/50/90 % | 2D error (box sides, median) | world landmarks in, "
        "PA-MPJPE mm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in report["models"].items():
        k = row["kinematic"]
        lines.append(
            f"| {name} | {k['hands']} | {k['pa_mpjpe_mm']} ({k['pa_mpjpe_mm_p90']}) | "
            f"{k['pa_mpvpe_mm']} | {k['length_within_10pct']:.3f} | "
            f"{' / '.join(map(str, k['length_ratio_quantiles_10_50_90']))} | "
            f"{k['kp2d_error_box_sides_median']} | "
            f"{k['world_landmarks_input_pa_mpjpe_mm']} |"
        )
    reals = {n: r["real"] for n, r in report["models"].items() if r.get("real")}
    if reals:
        lines += [
            "",
            "## Real photos, annotated boxes given (PCK, threshold x box's longer side)",
            "",
            "| keypoints | PCK@0.05 | PCK@0.10 | PCK@0.15 |",
            "|---|---|---|---|",
        ]
        first = next(iter(reals.values()))
        lm = first["landmarks"]
        lines.append(
            f"| landmark network (the input) | {lm['pck@0.05']} | {lm['pck@0.10']} | "
            f"{lm['pck@0.15']} |"
        )
        for name, r in reals.items():
            for key, label in (
                ("mesh_full_image_camera", "full-image camera"),
                ("mesh_crop_camera", "crop camera"),
                ("mesh_with_mediapipe_offset", "full-image camera, + MediaPipe definition offset"),
            ):
                if key not in r:
                    continue
                s = r[key]
                lines.append(
                    f"| {name}: mesh, {label} | {s['pck@0.05']} | {s['pck@0.10']} | "
                    f"{s['pck@0.15']} |"
                )
        lines += [
            "",
            f"{first['hands']} hands; the front end called {first['called_left']} of "
            "them left (mirrored in and out). Median 2D distances, annotated box sides:",
        ]
        for name, r in reals.items():
            dists = r["median_error_box_sides"].items()
            lines.append(f"- {name}: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in dists))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m training.keypoints.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--checkpoint", type=Path, default=Path("models/keypoint_regressor.pt"))
    p.add_argument(
        "--compare",
        nargs="*",
        default=[],
        metavar="NAME=PATH",
        help="more checkpoints, as extra rows",
    )
    p.add_argument("--count", type=int, default=1000, help="kinematic held-out hands")
    p.add_argument("--seed", type=int, default=20261215, help="kinematic held-out seed")
    p.add_argument("--root", type=Path, default=Path("../shared/realhands-dev"))
    p.add_argument(
        "--model-dir",
        type=Path,
        default=Path("models"),
        help="where the front end's models are (handtex.runtime.models.load_models)",
    )
    p.add_argument(
        "--data-config",
        type=Path,
        default=None,
        help="run config whose keypoints.data (noise, camera) draws the kinematic "
        "held-out for every row (default: each checkpoint's own)",
    )
    p.add_argument("--output", default="keypoint_regressor_eval", help="results file stem")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    from training.config import load_config
    from training.keypoints.model import load_keypoint_regressor

    torch.set_num_threads(2)
    runs = {"default": args.checkpoint}
    runs.update(dict(item.split("=", 1) for item in args.compare))
    argv_text = " ".join(argv if argv is not None else sys.argv[1:])
    report = {"command": f"python -m training.keypoints.evaluate {argv_text}".strip(), "models": {}}
    data = None
    if args.data_config is not None:
        data = load_config(args.data_config)["keypoints"]["data"]
        report["data_config"] = str(args.data_config)
    for name, path in runs.items():
        model, state = load_keypoint_regressor(path)
        row = {
            "checkpoint": str(path),
            "step": state.get("step"),
            "config": state.get("regressor"),
            "kinematic": kinematic(model, state, args.count, args.seed, data),
        }
        if (args.root / "INDEX.json").is_file():
            noise = ((state.get("config") or {}).get("data") or {}).get("noise") or {}
            row["real"] = real(model, args.root, args.model_dir, noise.get("offset_mm"))
        report["models"][name] = row
        log.info("%s: %s", name, json.dumps(row["kinematic"]))
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(json.dumps(report, indent=1) + "\n")
    (RESULTS / f"{args.output}.md").write_text(markdown(report))
    sys.stdout.write(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
