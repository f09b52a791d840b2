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
the fit's milliseconds.

`--renders N` adds realistic renders end to end (`score_renders`): N full photos of the
synthetic engine (seed `RENDER_SEED`, which no training uses) through the service's front
end and fit, PA-MPJPE of the fitted mesh's keypoints against the render's 3D truth beside
MediaPipe's world landmarks of the same crops, and the fit's levers one at a time.
`--real-root DIR` adds the fit's levers on the annotated real photos of DIR (`real_levers`,
bench real's protocol; for measuring only). Writes bench/results/fit.{json,md}.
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
# Renders no training uses: the fit's corrections learn on 3_000_031
# (training.keypoints.fit_correction), bench realism scores 3_000_017 and calibrates on 3_000_019.
RENDER_SEED = 3_000_029
SERVICE_FIT = "the service's fit (fused, corrected world landmarks, offsets, new settings)"
ROBUST3_FIT = "the service's fit at the robust 2D loss c = 3 sigma (before 2026-12-23)"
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
    parser.add_argument(
        "--renders",
        type=int,
        default=0,
        help="also score this many realistic renders end to end (front end + fit) against "
        "MediaPipe's world landmarks; 0: the kinematic held-out only",
    )
    parser.add_argument(
        "--render-seed", type=int, default=RENDER_SEED, help="engine seed of the scored renders"
    )
    parser.add_argument(
        "--render-preset",
        default=None,
        help="engine preset of the scored renders (training.synth.presets, e.g. "
        "+straight_fingers); default: the engine's default configuration",
    )
    parser.add_argument(
        "--real-root",
        type=Path,
        default=None,
        help="also measure the fit's levers one at a time on the annotated real photos of "
        "this folder (e.g. ../shared/realhands-dev; for measuring only)",
    )
    parser.add_argument("--output", default="fit", help="results file stem")


def command_line(args: argparse.Namespace) -> str:
    """The command that reproduces `args`: the held-out's size, seed and start always, then
    every option that differs from its default (`handtex.command_line`)."""
    from handtex.command_line import reproducing_command

    return reproducing_command(
        "python -m bench fit", add_arguments, args, ("count", "seed", "start")
    )


def settings_before_issue_24():
    """The fit's `FitSettings` before issue 24, for its "before" levers: its prior weight,
    iterations, robust 2D loss and bounds (about the rest pose); the stopping rule is today's."""
    from handtex.fit import FitSettings

    return FitSettings(pose_prior_weight=0.5, max_iterations=8, robust_2d=3.0, pose_neutral="rest")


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


def render_config(args: argparse.Namespace):
    """The engine's `SynthConfig` of the scored renders (`--render-preset`, else the engine's
    default); an unknown preset ends the run with the known ones."""
    from training.synth.presets import preset

    try:
        return preset(args.render_preset, count=args.renders)
    except KeyError as err:
        raise SystemExit(f"--render-preset: {err}") from err


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from tqdm import tqdm

    from bench.machine import load_average
    from handtex.assets import load_asset
    from handtex.camera import CROP_SIZE, FOCAL_LENGTH, full_image_focal, intrinsics
    from handtex.fit import HandFitter
    from handtex.hand_layer import forward
    from handtex.pose_metrics import pa_mpjpe
    from handtex.pose_prior import PosePrior

    # The renders' engine first, so that a wrong preset stops the run before the held-out.
    if args.render_preset is not None and not args.renders:
        raise SystemExit("--render-preset sets the engine of the scored renders: add --renders N")
    config = render_config(args) if args.renders else None
    asset = load_asset()
    fitter = HandFitter(asset)
    # The held-out hands come from the engine's prior (its default neutral), whatever the
    # fit's bounds are about.
    held_out_prior = PosePrior.from_asset(asset)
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
        verts, kp, kp2d = held_out_hand(rng, asset, held_out_prior, k)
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
        "command": command_line(args),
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
    if args.renders:
        from handtex.runtime.models import load_models

        models = pipeline.models if pipeline is not None else load_models(args.model_dir)
        report["renders"] = score_renders(args, models, config)
        report["machine"]["loadavg_1_5_15"] = load_average()
    if args.real_root is not None:
        from handtex.runtime.models import load_models

        models = pipeline.models if pipeline is not None else load_models(args.model_dir)
        report["real_levers"] = real_levers(args.real_root, models)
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
            *(renders_markdown(r["renders"]) if "renders" in r else []),
            *(real_levers_markdown(r["real_levers"]) if "real_levers" in r else []),
            "",
        ]
    )


# -- realistic renders end to end -------------------------------------------------------------


def truth_on_landmark_definitions(render, asset, offsets: np.ndarray) -> np.ndarray:
    """A render's true keypoints (21, 3) moved onto the landmark network's joint definitions
    (`offsets` (21, 3), bone frames, as the fit uses them), in the photo's frame (a left
    render's mirrored): the fair truth for MediaPipe's own world landmarks."""
    from handtex.fit import keypoint_bone_frames
    from handtex.hand_layer import forward

    out = forward(
        asset, render.global_orient, render.hand_pose.reshape(15, 3), render.betas, skin=False
    )
    rot = out.transforms[keypoint_bone_frames(asset.parents), :3, :3]
    move = np.einsum("kij,kj->ki", rot, offsets)
    if render.side == "left":  # the pose is the unmirrored right hand's
        move = move * np.array([-1.0, 1.0, 1.0])
    return render.keypoints_3d + move


def score_renders(args: argparse.Namespace, models, config=None) -> dict:
    """`args.renders` realistic renders (seed `args.render_seed`, engine `config`:
    `render_config`; half mirrored into left hands) through the service's front end (given
    the true keypoints' box, side from the landmark network) and fit; PA-MPJPE (mm) of the
    fitted mesh's keypoints against the render's 3D truth, beside MediaPipe's world
    landmarks of the same crops (the kept crop's, and the crops' fused), and the fit's levers
    one at a time."""
    import dataclasses

    from tqdm import tqdm

    from handtex.fit import FitSettings, HandFitter
    from handtex.fit_correction import FitCorrection, fuse_world_landmarks
    from handtex.pose_metrics import pa_mpjpe, pck
    from handtex.runtime.pipeline import Pipeline
    from training.keypoints.renders import full_renders

    service = Pipeline(models)
    correction = service.fit_correction
    offsets = correction.definition_offsets
    old = settings_before_issue_24()

    def fused(h, side):
        return fuse_world_landmarks(h.crop_world, h.crop_presence)

    screen_depth = FitCorrection(screen_depth=True)  # the crops fused after the blend, uncorrected

    levers = {  # name -> (fitter, world landmarks it fits to)
        "fit before issue 24 (kept crop's world landmarks, no corrections)": (
            HandFitter(models.asset, old),
            lambda h, side: h.world_landmarks,
        ),
        "+ fused world landmarks": (HandFitter(models.asset, old), fused),
        "+ fused + definition offsets": (HandFitter(models.asset, old, offsets), fused),
        "+ fused + world correction": (HandFitter(models.asset, old), service.fit_world),
        ROBUST3_FIT: (
            HandFitter(models.asset, dataclasses.replace(FitSettings(), robust_2d=3.0), offsets),
            service.fit_world,
        ),
        SERVICE_FIT: (service.fitter, service.fit_world),
    }
    err: dict[str, list[float]] = {
        "mediapipe_world": [],
        "mediapipe_world_on_its_definitions": [],
        "mediapipe_world_fused": [],
        "mediapipe_world_fused_with_screen_depth": [],
        "world_corrected": [],
        **{name: [] for name in levers},
    }
    pred2d: dict[str, list[np.ndarray]] = {
        "landmarks": [],
        ROBUST3_FIT: [],
        "fit (the service's)": [],
    }
    truth2d, norms, sides_ok, fit_ms = [], [], [], []

    def pa(a: np.ndarray, b: np.ndarray) -> float:
        return float(1000.0 * pa_mpjpe(a[None], b[None])[0])

    renders = full_renders(args.render_seed, args.renders, config)
    for r in tqdm(renders, total=args.renders, desc="renders"):
        size = (r.image.shape[1], r.image.shape[0])
        hand = service.find_hands(r.image, r.box)[0]
        side = hand.side
        sides_ok.append(side == r.side)
        truth = r.keypoints_3d
        err["mediapipe_world"].append(pa(hand.world_landmarks, truth))
        if offsets is not None:
            moved = truth_on_landmark_definitions(r, models.asset, offsets)
            err["mediapipe_world_on_its_definitions"].append(pa(hand.world_landmarks, moved))
        err["mediapipe_world_fused"].append(pa(fused(hand, side), truth))
        blended = screen_depth.fused_world(
            crop_world=hand.crop_world,
            crop_landmarks=hand.crop_landmarks,
            crop_presence=hand.crop_presence,
        )
        err["mediapipe_world_fused_with_screen_depth"].append(pa(blended, truth))
        err["world_corrected"].append(pa(service.fit_world(hand, side), truth))
        focal, _, k = service.full_camera(size)
        init = service.keypoint_init(hand, side, size, focal)
        for name, (fitter, world_of) in levers.items():
            fit = fitter.fit(hand.keypoints, k, world=world_of(hand, side), side=side, init=init)
            err[name].append(pa(fit.keypoints, truth))
            if name == SERVICE_FIT:
                pred2d["fit (the service's)"].append(fit.keypoints_2d)
                fit_ms.append(fit.ms)
            elif name == ROBUST3_FIT:
                pred2d[ROBUST3_FIT].append(fit.keypoints_2d)
        pred2d["landmarks"].append(hand.keypoints)
        truth2d.append(r.keypoints_2d)
        norms.append(float(np.max(r.box[2:] - r.box[:2])))
    out = {
        "renders": args.renders,
        "seed": args.render_seed,
        "preset": args.render_preset or "default",
        "pa_mpjpe_mm": {k: _stats(np.asarray(v)) for k, v in err.items() if v},
        "handedness_accuracy": round(float(np.mean(sides_ok)), 4),
        "fit_ms": _stats(np.asarray(fit_ms)),
        "pck_2d": {},
        "correction": {k: v for k, v in correction.info.items() if k != "asset_sha256"},
    }
    gt = np.stack(truth2d)
    for name, preds in pred2d.items():
        table = pck(np.stack(preds), gt, np.ones(gt.shape[:2]), np.asarray(norms), (0.05, 0.10))
        out["pck_2d"][name] = {f"pck@{t:.2f}": round(v, 4) for t, v in table.items()}
    ours = out["pa_mpjpe_mm"][SERVICE_FIT]["mean"]
    for ref in ("mediapipe_world", "mediapipe_world_on_its_definitions"):
        if ref in out["pa_mpjpe_mm"]:
            mp = out["pa_mpjpe_mm"][ref]["mean"]
            out[f"lower_than_{ref}"] = round(1.0 - ours / mp, 4)
    return out


def renders_markdown(r: dict) -> list[str]:
    """The renders section of fit.md."""
    e = r["pa_mpjpe_mm"]
    lines = [
        "",
        f"## Realistic renders end to end (`--renders {r['renders']}`, engine seed {r['seed']})",
        "",
        f"Full synthetic photos of the engine's {r.get('preset', 'default')} configuration, "
        "every other one mirrored "
        "into a left hand, through the service's front end (given the true keypoints' box, "
        f"side from the landmark network: right {r['handedness_accuracy']:.1%} of the time) "
        "and fit. PA-MPJPE against the render's 3D keypoints (our asset's joint definitions); "
        "*on its definitions*: MediaPipe's world landmarks against the truth moved onto "
        "MediaPipe's joint definitions by the offsets the fit learned (a fairer reference for "
        "MediaPipe, which is not trained to our asset's joints).",
        "",
        "| 3D keypoints | PA-MPJPE mm (mean / p50 / p90) |",
        "|---|---|",
    ]
    for name, s in e.items():
        label = name.replace("_", " ")
        lines.append(f"| {label} | {s['mean']} / {s['p50']} / {s['p90']} |")
    lines += [""]
    for ref in ("mediapipe_world", "mediapipe_world_on_its_definitions"):
        key = f"lower_than_{ref}"
        if key in r:
            lines.append(f"- The service's fit is {r[key]:.1%} lower than {ref.replace('_', ' ')}.")
    lines += ["", "| 2D keypoints on the renders | PCK@0.05 | PCK@0.10 |", "|---|---|---|"]
    for name, t in r["pck_2d"].items():
        lines.append(f"| {name} | {t['pck@0.05']} | {t['pck@0.10']} |")
    c = r["correction"]
    lines += [
        "",
        f"Fit: {r['fit_ms']['p50']} ms p50 ({r['fit_ms']['p90']} p90) under the machine's load.",
        "",
        f"Corrections (models/fit_correction.npz): {c.get('data', 'none')}; command "
        f"`{c.get('command', '')}`; offsets from {c.get('offset_renders')} well-read right "
        f"hands; world correction ridge {c.get('ridge')}, validation PA-MPJPE "
        f"{c.get('validation_pa_mpjpe_mm_fused')} mm fused -> "
        f"{(c.get('validation_pa_mpjpe_mm_by_ridge') or {}).get(str(c.get('ridge')))} mm "
        "corrected.",
    ]
    return lines


# -- the fit's levers on real photos ----------------------------------------------------------


def real_levers(root: Path, models) -> dict:
    """PCK of the fitted mesh's 2D keypoints on the annotated hands of `root` (bench real's
    protocol: the box given, side from the landmark network) for the fit before issue 24, each
    lever alone on top of it, and the service's fit, beside the landmarks themselves; with
    the fit's milliseconds (p50). For measuring only: nothing here is learned from the photos."""
    import dataclasses

    from tqdm import tqdm

    from bench.real import pck_table
    from handtex.fit import FitSettings, HandFitter
    from handtex.fit_correction import agreement_weights
    from handtex.runtime.pipeline import Pipeline
    from handtex.runtime.real_photos import annotated, load_index, read_photo, source_of

    service = Pipeline(models)
    corr = service.fit_correction
    old = settings_before_issue_24()
    new = FitSettings()
    robust3 = dataclasses.replace(new, robust_2d=3.0)

    def raw(h, side):
        return h.world_landmarks

    fused_corrected = service.fit_world  # the correction's own input, fused and corrected

    def fitter(settings, offsets=None):
        return HandFitter(models.asset, settings, offsets)

    offsets = corr.definition_offsets
    levers = {  # name -> (fitter, world landmarks of a hand, 2D weights or None)
        "fit before issue 24": (fitter(old), raw, False),
        "+ 2D weights from the crops' agreement": (fitter(old), raw, True),
        "+ prior strength 0.2 (was 0.5)": (
            fitter(dataclasses.replace(old, pose_prior_weight=0.2)),
            raw,
            False,
        ),
        "+ looser robust 2D loss, c = 6 sigma (not taken: kinematic 5.3 mm)": (
            fitter(dataclasses.replace(old, robust_2d=6.0)),
            raw,
            False,
        ),
        "+ 16 iterations (was 8)": (
            fitter(dataclasses.replace(old, max_iterations=16)),
            raw,
            False,
        ),
        "+ learned joint-definition offsets": (fitter(old, offsets), raw, False),
        "+ fused, corrected world landmarks": (fitter(old), fused_corrected, False),
        "+ offsets + fused, corrected world landmarks": (
            fitter(old, offsets),
            fused_corrected,
            False,
        ),
        "the service's fit at the robust 2D loss c = 3 sigma (before 2026-12-23)": (
            fitter(robust3, offsets),
            fused_corrected,
            False,
        ),
        "the service's fit (offsets, fused corrected world, prior 0.2, 16 iterations, c = 4)": (
            fitter(new, offsets),
            fused_corrected,
            False,
        ),
        "the service's fit + 2D weights from the crops' agreement": (
            fitter(new, offsets),
            fused_corrected,
            True,
        ),
    }
    entries = annotated(load_index(root))
    hands, preds, ms = [], {"landmarks": []}, {}
    for e in tqdm(entries, desc="real levers"):
        photo = read_photo(e["path"])
        box = np.asarray(e["bbox"], np.float64)
        norm = float(np.max(box[2:] - box[:2]))
        hands.append(
            {
                "keypoints": np.asarray(e["keypoints_2d"], np.float64),
                "source": source_of(e),
                "norm": norm,
            }
        )
        hand = service.find_hands(photo, box)[0]
        size = (photo.shape[1], photo.shape[0])
        focal, _, k = service.full_camera(size)
        init = service.keypoint_init(hand, hand.side, size, focal)
        preds["landmarks"].append(hand.keypoints)
        for name, (fit_, world_of, weighted) in levers.items():
            w = None
            if weighted:
                w = agreement_weights(hand.crop_landmarks, hand.crop_presence, norm)
            fit = fit_.fit(
                hand.keypoints,
                k,
                weights=w,
                world=world_of(hand, hand.side),
                side=hand.side,
                init=init,
            )
            preds.setdefault(name, []).append(fit.keypoints_2d)
            ms.setdefault(name, []).append(fit.ms)
    return {
        "root": str(root),
        "hands": len(hands),
        "pck": {name: pck_table(p, hands) for name, p in preds.items()},
        "fit_ms_p50": {name: round(float(np.median(v)), 2) for name, v in ms.items()},
    }


def real_levers_markdown(r: dict) -> list[str]:
    """The real-photo levers section of fit.md."""
    sources = [k for k in r["pck"]["landmarks"] if k not in ("all", "hands")]
    head = " | ".join(f"{s} @0.05 / @0.10" for s in sources)
    lines = [
        "",
        f"## The fit's levers on real photos (`--real-root {r['root']}`, {r['hands']} hands)",
        "",
        "The box given, the side from the landmark network (bench real's protocol); each "
        "lever alone on top of the fit before issue 24, then the service's. PCK of the mesh's "
        "projected keypoints; fit ms p50 on this loaded machine. The settings were chosen "
        "among a few on these same photos (no learning from them), so the margins are "
        "optimistic.",
        "",
        f"| keypoints | all @0.05 / @0.10 | {head} | fit ms |",
        "|---|---|" + "---|" * len(sources) + "---|",
    ]
    for name, t in r["pck"].items():
        cells = " | ".join(f"{t[s]['pck@0.05']:.3f} / {t[s]['pck@0.10']:.3f}" for s in sources)
        ms = r["fit_ms_p50"].get(name, "")
        lines.append(
            f"| {name} | {t['all']['pck@0.05']:.3f} / {t['all']['pck@0.10']:.3f} | {cells} | {ms} |"
        )
    return lines
