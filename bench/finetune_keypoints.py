"""`python -m bench finetune --regressor keypoints`: the paper's fine-tuning on the keypoint
regressor, control vs H / H&M / H&M* over several seeds.

From the committed keypoint regressor, each (variant, seed) runs the `finetune` stage in its
keypoint mode (`training.keypoints.finetune`) on the same renders; a seed fixes the batches,
so the variants of one seed differ only in the texture path and a per-seed difference to the
control is paired. Every model is scored on:
1. held-out renders with occlusion labels (synth seed --heldout-seed, read by the landmark
   network given the true box): PCK@0.05/0.10/0.15 for All / Visible / Occluded keypoints
   (the mesh's keypoints through the regressor's crop camera, onto the render), PA-MPJPE
   and PA-MPVPE, and the landmark network's own PCK beside them;
2. the kinematic held-out (`training.keypoints.evaluate.kinematic`, the base's noise model:
   what the regressor was trained for), PA-MPJPE;
3. the real dev photos (`--root`, 18 annotated hands, no occlusion labels: All only): the
   service's path given the box (landmark network -> this regressor -> the fit,
   `handtex.runtime.pipeline.Pipeline`), PCK of the regressor's own keypoints and of the
   fitted mesh.
Spread: mean, sample std, min and max over seeds, and the same for the paired difference to
the control. Writes bench/results/<output>.{json,md}.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
log = logging.getLogger("bench.finetune_keypoints")
SUBSETS = ("all", "visible", "occluded")
KEYS = ("pck@0.05", "pck@0.10", "pck@0.15", "pa_mpjpe_mm", "pa_mpvpe_mm")


class TorchKeypointSession:
    """An onnxruntime-style `run(names, feed)` over a torch `KeypointRegressor`, so that the
    service's pipeline (`Models.regress_keypoints`) runs a checkpoint that has no graph."""

    def __init__(self, model) -> None:
        self.model = model.eval()

    def run(self, names, feed: dict) -> list[np.ndarray]:
        import torch

        with torch.no_grad():
            p = self.model(
                torch.from_numpy(feed["keypoints_2d"]), torch.from_numpy(feed["world_landmarks"])
            )
        outs = {
            "cam": p.cam,
            "crop_center": p.crop_center,
            "crop_size": p.crop_size,
            "global_orient": p.global_orient,
            "hand_pose": p.hand_pose,
            "betas": p.betas,
        }
        return [outs[n].numpy() for n in names]


class RealPhotos:
    """The annotated dev hands, read once by the landmark network given their boxes (the
    service's default front-end settings); `score(model)` runs the rest of the service path."""

    def __init__(self, root: Path, model_dir: Path) -> None:
        from handtex.frontend.pipeline import HandFrontEnd
        from handtex.runtime.models import load_models
        from handtex.runtime.real_photos import load_index, read_photo, source_of

        self.models = load_models(model_dir, threads=1)
        frontend = HandFrontEnd(self.models.frontend.palm, self.models.frontend.landmarks)
        self.hands = []
        for e in load_index(root):
            if e["keypoints_2d"] is None or e["bbox"] is None:
                continue
            photo, box = read_photo(e["path"]), np.asarray(e["bbox"], np.float64)
            self.hands.append(
                {
                    "photo": photo,
                    "box": box,
                    "source": source_of(e),
                    "keypoints": np.asarray(e["keypoints_2d"], np.float64),
                    "norm": float(np.max(box[2:] - box[:2])),
                    "hand": frontend.landmarks_in_box(photo, box),
                }
            )

    def score(self, model) -> dict:
        import dataclasses

        from bench.real import pck_table
        from handtex.fit import hand_keypoints_2d
        from handtex.runtime.pipeline import Pipeline

        models = dataclasses.replace(self.models, keypoint_session=TorchKeypointSession(model))
        pipeline = Pipeline(models)
        fitted, alone = [], []
        for h in self.hands:
            hand, photo = h["hand"], h["photo"]
            height, width = photo.shape[:2]
            fitted.append(pipeline.fit_hand(hand, hand.side, (width, height)).keypoints_2d)
            focal, _, k = pipeline.full_camera((width, height))
            start = pipeline.keypoint_init(hand, hand.side, (width, height), focal)
            alone.append(hand_keypoints_2d(models.asset, start, k, hand.side))  # as bench real
        return {
            "regressor": pck_table(alone, self.hands)["all"],
            "fitted": pck_table(fitted, self.hands)["all"],
        }

    def landmarks(self) -> dict:
        from bench.real import pck_table

        return pck_table([h["hand"].keypoints for h in self.hands], self.hands)["all"]


def gradient_balance(
    model,
    layer,
    asset: str,
    train_set,
    completer_path: Path,
    max_samples: int,
    shape_grad: bool,
    batches: int = 8,
    batch_size: int = 8,
) -> dict:
    """Median gradient norms over the regressor's weights of L_base and of L_tex (unweighted)
    at the start, on the first training batches of seed 0: what lambda_tex has to bridge for
    the texture term to steer the head at all (clipping rescales only their sum)."""
    from types import SimpleNamespace

    import torch

    from handtex.assets import load_asset
    from training.keypoints.finetune import crop_camera, forward
    from training.photometric import MeshTopology, predicted_camera_vertices, texture_loss
    from training.stages.keypoints import LossConfig, prediction_losses
    from training.stages.warmup import load_completer

    completer = load_completer(completer_path).requires_grad_(False)
    mesh = MeshTopology(load_asset(asset))
    params = [p for p in model.parameters() if p.requires_grad]

    def norm(loss) -> float:
        grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
        return float(torch.sqrt(sum((g**2).sum() for g in grads if g is not None)))

    base, tex = [], []
    model.train()
    for step in range(batches):
        rng = np.random.default_rng([0, step])
        b = train_set.batch(rng.integers(len(train_set), size=batch_size))
        pred, out = forward(model, layer, b)
        translation, k = crop_camera(pred)
        vertices = out.vertices
        if not shape_grad:  # as the fine-tune's L_tex sees the mesh
            vertices = layer(pred.global_orient, pred.hand_pose, pred.betas.detach()).vertices
        verts = predicted_camera_vertices(
            SimpleNamespace(vertices=vertices, cam_t=translation), False
        )
        base.append(norm(prediction_losses(pred, out.keypoints, b, LossConfig())["loss"]))
        tex.append(
            norm(texture_loss(b["image"], verts, k, completer, mesh, max_samples=max_samples).loss)
        )
    model.eval()
    return {
        "batches": batches,
        "grad_norm_base_median": float(np.median(base)),
        "grad_norm_tex_median": float(np.median(tex)),
        "ratio_median": float(np.median(np.divide(base, tex))),
    }


def texture_loss_probe(
    model,
    truth,
    layer,
    heldout,
    asset: str,
    completer_path: Path,
    max_samples: int,
    count: int = 64,
) -> dict:
    """Where L_tex points: per held-out render (the first `count`), L_tex of the regressor's
    mesh and of the true mesh (its pose, shape and best crop camera, `TruthRegressor`), each
    textured by the frozen completer from what it back-projects. A loss whose value at the
    truth is not below its value at the prediction cannot pull the prediction to the truth."""
    import torch

    from handtex.assets import load_asset
    from training.keypoints.finetune import crop_camera
    from training.photometric import MeshTopology, texture_loss
    from training.stages.warmup import load_completer

    completer = load_completer(completer_path).requires_grad_(False)
    mesh = MeshTopology(load_asset(asset))
    model.eval()
    losses = {"regressor": [], "truth": []}
    with torch.no_grad():
        for i in range(min(count, len(heldout))):
            batch = heldout.batch(np.array([i]))
            preds = {
                "regressor": model(batch["keypoints_2d"], batch["world_landmarks"]),
                "truth": truth.prediction(slice(i, i + 1)),
            }
            for name, pred in preds.items():
                verts = layer(pred.global_orient, pred.hand_pose, pred.betas).vertices
                translation, k = crop_camera(pred)
                gen = torch.Generator().manual_seed(i)
                losses[name].append(
                    float(
                        texture_loss(
                            batch["image"],
                            verts + translation[:, None],
                            k,
                            completer,
                            mesh,
                            max_samples=max_samples,
                            generator=gen,
                        ).loss
                    )
                )
    reg, tru = np.array(losses["regressor"]), np.array(losses["truth"])
    return {
        "renders": len(reg),
        "median_regressor": float(np.median(reg)),
        "median_truth": float(np.median(tru)),
        "share_truth_lower": float(np.mean(tru < reg)),
    }


def render_scores(model, layer, heldout) -> dict:
    """{subset: {metric: value}} on the held-out renders."""
    from training.keypoints.finetune import predict_rows
    from training.stages.evaluate import pose_metrics

    rows = pose_metrics(predict_rows(model, layer, heldout))
    return {r["subset"]: {k: r[k] for k in (*KEYS, "count")} for r in rows}


def paired_bootstrap(
    paths: dict[str, dict[int, Path]], layer, heldout, resamples: int = 1000
) -> dict:
    """Held-out sampling error of each variant's gain: the held-out hands resampled with
    replacement (the same draw for every model), the seed-averaged PCK@0.10 difference to the
    control recomputed per draw; its 2.5 / 50 / 97.5 % quantiles, All and Occluded."""
    from handtex.pose_metrics import pck
    from training.keypoints.finetune import predict_rows
    from training.keypoints.model import load_keypoint_regressor
    from training.stages.evaluate import keypoint_box_side

    kp2d = {
        v: {
            s: np.stack(predict_rows(load_keypoint_regressor(path)[0], layer, heldout)["kp2d"])
            for s, path in by.items()
        }
        for v, by in paths.items()
    }
    gt = heldout.keypoints_2d.astype(np.float64)
    conf = np.ones(gt.shape[:2])
    norm = keypoint_box_side(np.concatenate([gt, conf[..., None]], -1))
    draws = np.random.default_rng(0).integers(len(gt), size=(resamples, len(gt)))

    def score(pred: np.ndarray, idx: np.ndarray, select) -> float:
        sel = None if select is None else select[idx]
        return pck(pred[idx], gt[idx], conf[idx], norm[idx], (0.10,), sel)[0.10]

    out = {}
    for variant, by in kp2d.items():
        if variant == "control":
            continue
        seeds = [s for s in by if s in kp2d.get("control", {})]
        row = {}
        for subset, select in (("all", None), ("occluded", ~heldout.visible)):
            diffs = [
                np.mean(
                    [
                        score(by[s], idx, select) - score(kp2d["control"][s], idx, select)
                        for s in seeds
                    ]
                )
                for idx in draws
            ]
            row[subset] = [float(q) for q in np.quantile(diffs, [0.025, 0.5, 0.975])]
        out[variant] = row
    return {"resamples": resamples, "pck@0.10_minus_control_q025_q50_q975": out}


def spread(values: list[float]) -> dict:
    v = np.asarray(values, np.float64)
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
        "min": float(v.min()),
        "max": float(v.max()),
        "n": len(v),
    }


def flatten(scores: dict) -> dict[str, float]:
    """A model's scores as flat `source/subset/metric` keys (what the spreads are over)."""
    flat = {
        f"renders/{s}/{k}": v
        for s, row in scores["renders"].items()
        for k, v in row.items()
        if k != "count"
    }
    flat["kinematic/pa_mpjpe_mm"] = scores["kinematic"]["pa_mpjpe_mm"]
    for path, row in (scores.get("real") or {}).items():
        flat.update({f"real/{path}/{k}": v for k, v in row.items()})
    return flat


def summarise(runs: dict[str, dict[int, dict]]) -> dict:
    """Per variant, per flat metric: the spread over seeds, and of the paired difference to
    the control of the same seed."""
    out = {}
    control = runs.get("control", {})
    for variant, by_seed in runs.items():
        flats = {seed: flatten(s) for seed, s in by_seed.items()}
        keys = next(iter(flats.values())).keys()
        row = {k: spread([f[k] for f in flats.values()]) for k in keys}
        if variant != "control" and control:
            paired = [seed for seed in flats if seed in control]
            cflat = {seed: flatten(control[seed]) for seed in paired}
            for k in keys:
                row[k]["minus_control"] = spread([flats[s][k] - cflat[s][k] for s in paired])
        out[variant] = row
    return out


def run(args) -> int:
    import torch

    from bench.finetune_runs import pick_completer, slug, step_times
    from handtex.assets import load_asset
    from training.config import from_dict, to_dict
    from training.hand import HandLayer
    from training.keypoints.evaluate import kinematic
    from training.keypoints.model import load_keypoint_regressor
    from training.keypoints.renders import RendersConfig, load_renders
    from training.stages import finetune
    from training.stages.evaluate import finite_or_null

    torch.set_num_threads(args.threads)
    began = time.monotonic()
    work = Path(args.work_dir)
    completer = pick_completer(args.completer)
    renders = RendersConfig(
        folder=str(work),
        preset=args.preset_engine,
        seed=0,
        count=args.train_count,
        heldout_seed=args.heldout_seed,
        heldout_count=args.heldout_count,
        revision=args.engine_revision,
    )
    train_set, heldout = load_renders(renders)
    base, state = load_keypoint_regressor(args.keypoint_init)
    layer = HandLayer(load_asset(state["asset"]))
    base_data = (state.get("config") or {}).get("data")
    real = (
        RealPhotos(Path(args.root), Path(args.model_dir))
        if (Path(args.root) / "INDEX.json").is_file()
        else None
    )

    def scores(model) -> dict:
        out = {
            "renders": render_scores(model, layer, heldout),
            "kinematic": kinematic(model, state, args.kinematic_count, 20261215, base_data),
        }
        if real is not None:
            out["real"] = real.score(model)
        return out

    balance = gradient_balance(
        base, layer, state["asset"], train_set, completer, args.max_samples, args.shape_grad
    )
    log.info("gradient norms at the start: %s", balance)
    seeds = [int(s) for s in args.seeds.split(",")]
    variants = [v for v in args.variants.split(",") if v]
    runs: dict[str, dict[int, dict]] = {}
    paths: dict[str, dict[int, Path]] = {}
    minutes, step_s = {}, {}
    base_scores = scores(base)
    for seed in seeds:
        for variant in variants:
            cfg = from_dict(
                finetune.Config,
                {
                    "regressor": "keypoints",
                    "seed": seed,
                    "variant": variant,
                    "completer": str(completer),
                    "texture": {
                        "lambda_tex": args.lambda_tex,
                        "max_samples": args.max_samples,
                        "shape_grad": args.shape_grad,
                    },
                    "keypoints": {
                        "init": args.keypoint_init,
                        "renders": to_dict(renders),
                        "train": {
                            "steps": args.finetune_steps,
                            "batch_size": args.batch_size,
                            "lr": args.finetune_lr,
                            "warmup_steps": 20,
                            "threads": args.threads,
                            "log_every": 10,
                            "eval_every": args.finetune_steps,
                            "checkpoint_every": 50,
                        },
                    },
                },
            )
            # the control has no texture term: one control per seed serves every setting
            tag = (
                ""
                if variant == "control"
                else f"_lt{args.lambda_tex:g}" + ("" if args.shape_grad else "_shapefixed")
            )
            name = f"{slug(variant)}_s{seed}{tag}"
            # runs on renders of one engine revision stay apart from another's
            engine = f"{args.preset_engine}_{heldout.meta['engine_revision']}"
            run_dir = work / engine / name / "finetune"
            done = run_dir / "scores.json"
            t0 = time.monotonic()
            finetune.run(cfg, run_dir)
            minutes[name] = (time.monotonic() - t0) / 60
            step_s[name] = float(np.median(step_times(run_dir)))
            if not done.exists():  # scores are a function of the finished run: kept
                model, _ = load_keypoint_regressor(run_dir / "keypoint_regressor.pt")
                done.write_text(json.dumps(finite_or_null(scores(model))))
            runs.setdefault(variant, {})[seed] = json.loads(done.read_text())
            paths.setdefault(variant, {})[seed] = run_dir / "keypoint_regressor.pt"
            occ = runs[variant][seed]["renders"]["occluded"]["pck@0.10"]
            log.info("%s seed %d: occluded PCK@0.10 %.4f", variant, seed, occ)
    from training.keypoints.finetune import TruthRegressor, landmark_rows
    from training.stages.evaluate import pose_metrics

    truth_model = TruthRegressor(heldout)
    truth = render_scores(truth_model, layer, heldout)
    probe = texture_loss_probe(
        base, truth_model, layer, heldout, state["asset"], completer, args.max_samples
    )
    log.info("L_tex at the base's meshes and at the truth: %s", probe)
    bootstrap = paired_bootstrap(paths, layer, heldout)

    lm = {
        r["subset"]: {k: r[k] for k in ("pck@0.05", "pck@0.10", "pck@0.15", "count")}
        for r in pose_metrics(landmark_rows(heldout))
    }
    result = {
        "command": args.command,
        "scale": {
            "train_renders": len(train_set),
            "heldout_renders": len(heldout),
            "heldout_seed": args.heldout_seed,
            "engine_preset": args.preset_engine,
            "engine_revision": heldout.meta.get("engine_revision"),
            "train_engine_revision": train_set.meta.get("engine_revision"),
            "keypoint_init": args.keypoint_init,
            "seeds": seeds,
            "finetune_steps": args.finetune_steps,
            "batch_size": args.batch_size,
            "finetune_lr": args.finetune_lr,
            "lambda_tex": args.lambda_tex,
            "max_samples": args.max_samples,
            "completer": str(completer),
            "camera_grad": finetune.TextureConfig().camera_grad,
            "shape_grad": args.shape_grad,
            "kinematic_hands": args.kinematic_count,
            "threads": args.threads,
            "heldout_presence_median": float(np.median(heldout.presence)),
            "heldout_occluded_keypoints": int((~heldout.visible).sum()),
        },
        "landmarks": {"renders": lm, "real": real.landmarks() if real is not None else None},
        "truth_best_crop_camera": truth,
        "texture_loss_probe": probe,
        "bootstrap": bootstrap,
        "gradient_balance": balance,
        "base": base_scores,
        "runs": {v: {str(s): r for s, r in by.items()} for v, by in runs.items()},
        "summary": summarise(runs),
        "train_minutes": minutes,
        "median_step_s": step_s,
        "machine": _machine(began),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(json.dumps(finite_or_null(result), indent=1))
    (RESULTS / f"{args.output}.md").write_text(markdown(result))
    log.info("wrote %s", RESULTS / f"{args.output}.json")
    return 0


def _machine(began: float) -> dict:
    import os

    from bench.machine import cpu_model, load_average

    return {
        "cpus": os.cpu_count(),
        "cpu_model": cpu_model(),
        "load_average_at_end": load_average(),
        "wall_minutes": round((time.monotonic() - began) / 60, 1),
    }


def _pm(s: dict, digits: int = 3) -> str:
    return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def markdown(res: dict) -> str:
    s, summ = res["scale"], res["summary"]
    lines = [
        "# Texture-guided fine-tuning of the keypoint regressor (reduced scale)",
        "",
        f"Command: `{res['command']}`",
        "",
        f"From `{s['keypoint_init']}`, {s['finetune_steps']} steps at batch {s['batch_size']} "
        f"(lr {s['finetune_lr']}, lambda_tex {s['lambda_tex']}; detached in L_tex: camera "
        f"{not s['camera_grad']}, shape {not s['shape_grad']}) on {s['train_renders']} "
        "renders (engine preset "
        f"`{s['engine_preset']}`, revision {s['train_engine_revision']}), completer "
        f"`{s['completer']}`; seeds {s['seeds']}. Held-out: {s['heldout_renders']} renders "
        f"(seed {s['heldout_seed']}, {s['heldout_occluded_keypoints']} occluded keypoints, "
        f"landmark presence median {s['heldout_presence_median']:.2f}).",
        "",
        f"Gradient norms at the start (median over {res['gradient_balance']['batches']} "
        f"batches): L_base {res['gradient_balance']['grad_norm_base_median']:.1f}, L_tex "
        f"{res['gradient_balance']['grad_norm_tex_median']:.3f} (ratio "
        f"{res['gradient_balance']['ratio_median']:.0f}); lambda_tex {s['lambda_tex']} puts the "
        "texture term's gradient at about "
        f"{s['lambda_tex'] / res['gradient_balance']['ratio_median']:.2f} of the base term's.",
        "",
        "Mean ± sample std over seeds; Δ = the paired difference to the control of the same "
        "seed (same batches), mean ± std [min, max].",
        "",
        "## Held-out renders",
        "",
        "| model | subset | PCK@0.05 | PCK@0.10 | Δ PCK@0.10 | PCK@0.15 | PA-MPJPE mm |",
        "|---|---|---|---|---|---|---|",
    ]
    lm = res["landmarks"]["renders"]
    for sub in SUBSETS:
        lines.append(
            f"| landmark network (input) | {sub} | {lm[sub]['pck@0.05']:.3f} | "
            f"{lm[sub]['pck@0.10']:.3f} | | {lm[sub]['pck@0.15']:.3f} | |"
        )
    tr = res["truth_best_crop_camera"]
    for sub in SUBSETS:
        lines.append(
            f"| truth pose, best crop camera (ceiling) | {sub} | "
            f"{tr[sub]['pck@0.05']:.3f} | {tr[sub]['pck@0.10']:.3f} | | "
            f"{tr[sub]['pck@0.15']:.3f} | |"
        )
    b = res["base"]["renders"]
    for sub in SUBSETS:
        lines.append(
            f"| base (committed) | {sub} | {b[sub]['pck@0.05']:.3f} | "
            f"{b[sub]['pck@0.10']:.3f} | | {b[sub]['pck@0.15']:.3f} | "
            f"{b[sub]['pa_mpjpe_mm']:.2f} |"
        )
    for variant, row in summ.items():
        for sub in SUBSETS:
            cells = {k: row[f"renders/{sub}/{k}"] for k in KEYS}
            g = cells.__getitem__
            d = g("pck@0.10").get("minus_control")
            delta = f"{_pm(d)} [{d['min']:+.3f}, {d['max']:+.3f}]" if d else ""
            lines.append(
                f"| {variant} | {sub} | {_pm(g('pck@0.05'))} | {_pm(g('pck@0.10'))} | "
                f"{delta} | {_pm(g('pck@0.15'))} | {_pm(g('pa_mpjpe_mm'), 2)} |"
            )
    pr = res["texture_loss_probe"]
    lines += [
        "",
        f"Where L_tex points (first {pr['renders']} held-out renders, frozen "
        f"completer): median L_tex of the base's mesh {pr['median_regressor']:.4f}, of the "
        f"true mesh with its best crop camera {pr['median_truth']:.4f}; the truth scores "
        f"lower on {pr['share_truth_lower']:.0%} of the renders.",
    ]
    boot = res["bootstrap"]
    lines += [
        "",
        f"Held-out sampling error ({boot['resamples']} paired bootstrap draws of the "
        "held-out hands): seed-averaged Δ PCK@0.10, 2.5 / 50 / 97.5 %:",
        "",
    ]
    for variant, row in boot["pck@0.10_minus_control_q025_q50_q975"].items():
        cells = "; ".join(
            f"{sub} " + " / ".join(f"{q:+.3f}" for q in qs) for sub, qs in row.items()
        )
        lines.append(f"- {variant}: {cells}")
    lines += [
        "",
        "## Kinematic held-out and real dev photos",
        "",
        "Kinematic: PA-MPJPE (mm) on the base's noise model. Real: the annotated dev "
        "hands given their boxes, PCK@0.10 (no occlusion labels: all keypoints), of the "
        "regressor's keypoints and of the fitted mesh (the service's output).",
        "",
        "| model | kinematic PA-MPJPE | real, regressor | Δ | real, fitted | Δ |",
        "|---|---|---|---|---|---|",
    ]
    real_lm = res["landmarks"]["real"]
    if real_lm:
        lines.append(f"| landmark network (input) | | {real_lm['pck@0.10']:.3f} | | | |")
    br = res["base"].get("real") or {}
    lines.append(
        f"| base (committed) | {res['base']['kinematic']['pa_mpjpe_mm']:.2f} | "
        f"{br.get('regressor', {}).get('pck@0.10', float('nan')):.3f} | | "
        f"{br.get('fitted', {}).get('pck@0.10', float('nan')):.3f} | |"
    )
    for variant, row in summ.items():
        cells = [_pm(row["kinematic/pa_mpjpe_mm"], 2)]
        for path in ("regressor", "fitted"):
            m = row.get(f"real/{path}/pck@0.10")
            d = (m or {}).get("minus_control")
            cells += [_pm(m) if m else "", f"{_pm(d)}" if d else ""]
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    m = res["machine"]
    lines += [
        "",
        f"Machine: {m['cpus']} CPUs ({m['cpu_model']}), shared; load average at the "
        f"end {m['load_average_at_end']}; wall {m['wall_minutes']} min. Median step "
        "seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in res["median_step_s"].items()),
        "",
    ]
    return "\n".join(lines)
