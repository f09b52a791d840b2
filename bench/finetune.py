"""Texture-guided fine-tuning benchmark: base vs control vs H / H&M / H&M* on held-out hands.

One base regressor is trained on synthetic hands (seed 0), then each variant fine-tunes its
head from it for the same steps on the same batches (`finetune` stage; `control` = lambda_tex
0), and every result is evaluated on the synthetic held-out set (seed --heldout-seed, used by
no training stage) with HaMeR's PCK protocol (All / Visible / Occluded) and PA-MPJPE.
Also: training-step time with and without the texture path (same machine state, this CPU),
for the bench's regressor and for the `default` preset, an overlay picture of base vs H, and
optional ablation rows (--ablations: extra H runs with other lambda_tex / edges / region).
This is a reduced scale (stated in the output): tiny models, minutes of CPU. Work files go
to --work-dir (re-running resumes / reuses them: use a fresh one after changing settings).
Writes bench/results/finetune.json (+ .md) and finetune_overlay.png.

`--regressor keypoints`: the same experiment on the keypoint regressor (the service's
default), several seeds, held-out renders and the real dev photos (`bench.finetune_keypoints`);
writes bench/results/finetune_keypoints.json (+ .md).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
VARIANTS = ["control", "H", "H&M", "H&M*"]
COMPLETERS = ["models/texture_prior.pt", "runs/warmup_cpu/warmup/completer.pt"]
log = logging.getLogger("bench.finetune")


# per --regressor: work dir, results name, training / held-out renders, lambda_tex, steps
MODE_DEFAULTS = {
    "image": ("runs/bench_finetune", "finetune", 256, 128, 0.1, 300),
    "keypoints": ("runs/finetune_keypoints", "finetune_keypoints", 1024, 256, 50.0, 250),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--regressor",
        choices=sorted(MODE_DEFAULTS),
        default="image",
        help="image: HaMeR's architecture (--preset); keypoints: the keypoint "
        "regressor from --keypoint-init on renders the landmark network "
        "read (seeds --seeds, scored on renders, kinematic hands and "
        "--root's real photos)",
    )
    parser.add_argument(
        "--work-dir",
        default=None,
        help="work files (default runs/bench_finetune; keypoints: "
        "runs/finetune_keypoints, renders cached there)",
    )
    parser.add_argument("--preset", default="tiny", help="regressor preset (image mode)")
    parser.add_argument(
        "--completer",
        default="",
        help=f"completer file; default: the first of {COMPLETERS} that exists",
    )
    parser.add_argument(
        "--train-count",
        type=int,
        default=None,
        help="training renders (default 256; keypoints: 1024)",
    )
    parser.add_argument("--heldout-seed", type=int, default=2_000_003)
    parser.add_argument(
        "--heldout-count",
        type=int,
        default=None,
        help="held-out renders (default 128; keypoints: 256)",
    )
    parser.add_argument(
        "--base-init",
        default="",
        help="start from this trained regressor.pt (e.g. runs/cpu/base/"
        "regressor.pt from configs/cpu.yaml) instead of training a base",
    )
    parser.add_argument("--base-steps", type=int, default=800)
    parser.add_argument(
        "--finetune-steps",
        type=int,
        default=None,
        help="fine-tuning steps (default 300; keypoints: 250)",
    )
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--base-lr", type=float, default=1e-3)
    parser.add_argument("--finetune-lr", type=float, default=1e-4)
    parser.add_argument(
        "--lambda-tex",
        type=float,
        default=None,
        help="L_tex weight (default 0.1; keypoints: 50, see configs/finetune_keypoints_cpu.yaml)",
    )
    parser.add_argument(
        "--camera-weight",
        type=float,
        default=0.05,
        help="weight of our camera term (training.losses) in base and "
        "fine-tuning; 0 = HaMeR's losses only",
    )
    parser.add_argument("--max-samples", type=int, default=2000)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument(
        "--ablations",
        default="",
        help="';'-separated H runs, each comma key=value texture overrides, "
        "e.g. 'lambda_tex=1.0;soft_edges=false'",
    )
    parser.add_argument("--timing-steps", type=int, default=4)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--output",
        default=None,
        help="results name: bench/results/<output>.json / .md / _overlay.png "
        "(default finetune; keypoints: finetune_keypoints)",
    )
    keypoints = parser.add_argument_group("keypoint regressor mode (--regressor keypoints)")
    keypoints.add_argument("--keypoint-init", default="models/keypoint_regressor.pt")
    keypoints.add_argument(
        "--seeds", default="0,1,2", help="fine-tuning seeds (batches and completer subsampling)"
    )
    keypoints.add_argument(
        "--preset-engine", default="baseline", help="render engine preset (training.synth.presets)"
    )
    keypoints.add_argument(
        "--engine-revision",
        default="",
        help="score caches made by an earlier engine revision (the suffix in their names, "
        "e.g. f429c32) instead of this checkout's (default)",
    )
    keypoints.add_argument(
        "--shape-grad",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="let L_tex move the betas (finetune.texture.shape_grad)",
    )
    keypoints.add_argument(
        "--kinematic-count",
        type=int,
        default=500,
        help="kinematic held-out hands (the base's noise model)",
    )
    keypoints.add_argument(
        "--root", default="../shared/realhands-dev", help="real photos (skipped when absent)"
    )
    keypoints.add_argument(
        "--model-dir", default="models", help="the service's models (front end, fit's asset)"
    )


def slug(name: str) -> str:
    return name.replace("&", "M").replace("*", "star").replace("=", "").replace(",", "_")


def pick_completer(arg: str) -> Path:
    for c in [arg] if arg else COMPLETERS:
        if Path(c).exists():
            return Path(c)
    raise FileNotFoundError(f"no completer: pass --completer (looked for {arg or COMPLETERS})")


def training_shards(work: Path, count: int) -> Path:
    """Render the training set once into shards (reused by every stage and re-run)."""
    from tqdm import tqdm

    from training.data.shards import ShardWriter
    from training.synth.engine import SynthConfig, SyntheticHands

    out = work / f"train_{count}"
    if not (out / "done").exists():
        ds = SyntheticHands(SynthConfig(count=count), seed=0)
        with ShardWriter(out, samples_per_shard=10_000) as w:
            for i in tqdm(range(count), desc="training set"):
                w.write(ds[i])
        (out / "done").write_text("")
    return out


def step_times(run_dir: Path) -> list[float]:
    rows = [json.loads(x) for x in (run_dir / "scalars.jsonl").read_text().splitlines()]
    return [r["time/step_s"] for r in rows if "time/step_s" in r]


def time_steps(preset: str, completer_path: Path, batch, steps: int, max_samples: int) -> dict:
    """Median seconds per fine-tuning step (head + frozen backbone) with / without L_tex."""
    import torch

    from handtex.assets import load_asset
    from training.losses import LossWeights, base_loss
    from training.models.regressor import Regressor
    from training.photometric import (
        MeshTopology,
        crop_intrinsics,
        predicted_camera_vertices,
        texture_loss,
    )
    from training.stages.warmup import load_completer

    torch.manual_seed(0)
    model = Regressor(preset)
    model.backbone.requires_grad_(False).eval()
    completer = load_completer(completer_path).requires_grad_(False)
    mesh, k = MeshTopology(load_asset()), crop_intrinsics(256)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-5)
    out = {}
    for with_tex in (False, True):
        times = []
        for i in range(steps + 1):
            t0 = time.perf_counter()
            pred = model(batch["image"])
            loss = base_loss(pred, batch, LossWeights())["loss"]
            if with_tex:
                loss = (
                    loss
                    + 0.1
                    * texture_loss(
                        batch["image"],
                        predicted_camera_vertices(pred),
                        k,
                        completer,
                        mesh,
                        max_samples=max_samples,
                    ).loss
                )
            opt.zero_grad()
            loss.backward()
            opt.step()
            if i:  # the first step warms caches up
                times.append(time.perf_counter() - t0)
        out["with_tex_s" if with_tex else "without_tex_s"] = sorted(times)[len(times) // 2]
    out["extra_s"] = out["with_tex_s"] - out["without_tex_s"]
    return out


def overlay(samples, models: dict, path: Path, count: int = 6) -> None:
    """Held-out crops with each model's predicted silhouette outline (base red, H green)."""
    import numpy as np
    import torch
    from PIL import Image

    from training.photometric import crop_intrinsics, predicted_camera_vertices
    from training.render import render_silhouette

    colours = {"base": (255, 40, 40), "H": (40, 255, 40), "control": (60, 140, 255)}
    tiles = []
    for s in samples[:count]:
        img = s.image.copy()
        for name, model in models.items():
            with torch.no_grad():
                out = model(torch.from_numpy(s.image)[None])
                a = (
                    render_silhouette(
                        predicted_camera_vertices(out),
                        model.hand.faces,
                        crop_intrinsics(256),
                        (256, 256),
                    )[0, 0].numpy()
                    > 0.5
                )
            edge = a & ~(
                np.roll(a, 1, 0) & np.roll(a, -1, 0) & np.roll(a, 1, 1) & np.roll(a, -1, 1)
            )
            img[edge] = colours.get(name, (255, 255, 0))
        tiles.append(img)
    Image.fromarray(np.concatenate(tiles, 1)).save(path)


def run(args: argparse.Namespace) -> int:
    fmt = "%(asctime)s %(levelname)s %(name)s: %(message)s"
    logging.basicConfig(level=logging.INFO, format=fmt)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import sys

    defaults = MODE_DEFAULTS[args.regressor]
    keys = ("work_dir", "output", "train_count", "heldout_count", "lambda_tex", "finetune_steps")
    for key, value in zip(keys, defaults, strict=True):
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.regressor == "keypoints":
        from bench import finetune_keypoints

        args.command = "python -m bench " + " ".join(sys.argv[1:])
        return finetune_keypoints.run(args)
    import numpy as np
    import torch

    from training.config import from_dict
    from training.data.torch_dataset import collate, to_tensors
    from training.regressor_loop import load_regressor
    from training.stages import base, finetune
    from training.stages.evaluate import finite_or_null, pose_metrics, predict
    from training.synth.engine import SynthConfig, SyntheticHands

    torch.set_num_threads(args.threads)
    began = time.monotonic()
    work = Path(args.work_dir)
    work.mkdir(parents=True, exist_ok=True)
    completer = pick_completer(args.completer)
    completer_step = torch.load(completer, map_location="cpu", weights_only=False).get("step")
    shards = training_shards(work, args.train_count)
    data = {"source": "shards", "paths": [str(shards)], "cache": True}
    train = {
        "batch_size": args.batch_size,
        "threads": args.threads,
        "log_every": 5,
        "checkpoint_every": 100,
    }
    loss = {"camera": args.camera_weight}
    t0 = time.monotonic()
    base_path = Path(args.base_init) if args.base_init else work / "base/regressor.pt"
    if not args.base_init:
        base_cfg = from_dict(
            base.Config,
            {
                "model": {"preset": args.preset},
                "data": data,
                "loss": loss,
                "train": {
                    **train,
                    "steps": args.base_steps,
                    "lr": args.base_lr,
                    "warmup_steps": 50,
                },
            },
        )
        base.run(base_cfg, work / "base")
    base_model = load_regressor(base_path)
    if base_model.preset.name != args.preset:
        raise SystemExit(
            f"--base-init {base_path} is not a {args.preset!r} regressor: "
            "pass the matching --preset"
        )
    base_minutes = (time.monotonic() - t0) / 60
    heldout_ds = SyntheticHands(SynthConfig(count=args.heldout_count), args.heldout_seed)
    heldout = [heldout_ds[i] for i in range(args.heldout_count)]

    def evaluate(model) -> list[dict]:
        return pose_metrics(predict(model, heldout, 16))

    runs = [(v, {}) for v in args.variants.split(",") if v]
    for spec in filter(None, args.ablations.split(";")):
        runs.append((f"H[{spec}]", dict(kv.split("=") for kv in spec.split(","))))
    rows = [{"variant": "base", **r} for r in evaluate(base_model)]
    ablations, minutes, times = [], {"base": base_minutes}, {}
    for name, tex in runs:
        variant = name if not tex else "H"
        texture = {"lambda_tex": args.lambda_tex, "max_samples": args.max_samples}
        texture.update({k: json.loads(v) for k, v in tex.items()})
        cfg = from_dict(
            finetune.Config,
            {
                "variant": variant,
                "init": str(base_path),
                "loss": loss,
                "completer": str(completer),
                "texture": texture,
                "data": data,
                "train": {
                    **train,
                    "steps": args.finetune_steps,
                    "lr": args.finetune_lr,
                    "warmup_steps": 20,
                },
            },
        )
        run_dir = work / slug(name) / "finetune"
        t0 = time.monotonic()
        finetune.run(cfg, run_dir)
        minutes[name] = (time.monotonic() - t0) / 60
        times[name] = float(np.median(step_times(run_dir)))
        tuned = load_regressor(run_dir / "regressor.pt")
        table = [{"variant": variant, **r} for r in evaluate(tuned)]
        if tex:
            ablations += [{**r, "texture": texture} for r in table]
        else:
            rows += table
        log.info(
            "%s: occluded PCK@0.10 %.4f",
            name,
            next(r for r in table if r["subset"] == "occluded")["pck@0.10"],
        )
    probe = collate([to_tensors(s) for s in heldout[: args.batch_size]])
    timing = {
        p: time_steps(p, completer, probe, args.timing_steps, args.max_samples)
        for p in dict.fromkeys([args.preset, "default"])
    }
    models = {"base": base_model}
    if (work / "H/finetune/regressor.pt").exists():
        models["H"] = load_regressor(work / "H/finetune/regressor.pt")
    RESULTS.mkdir(exist_ok=True)
    overlay(heldout, models, RESULTS / f"{args.output}_overlay.png")
    keys = ["variant", "subset", "pck@0.05", "pck@0.10", "pck@0.15", "pa_mpjpe_mm"]
    result = {
        "scale": {
            "regressor_preset": args.preset,
            "train_samples": args.train_count,
            "heldout_samples": args.heldout_count,
            "heldout_seed": args.heldout_seed,
            "base_steps": args.base_steps if not args.base_init else None,
            "base_init": args.base_init or None,
            "camera_weight": args.camera_weight,
            "finetune_steps": args.finetune_steps,
            "batch_size": args.batch_size,
            "base_lr": args.base_lr,
            "finetune_lr": args.finetune_lr,
            "lambda_tex": args.lambda_tex,
            "max_samples": args.max_samples,
            "completer": str(completer),
            "camera_grad": finetune.TextureConfig().camera_grad,
            "completer_step": completer_step,
            "threads": args.threads,
        },
        "rows": [{k: r[k] for k in keys} for r in rows],
        "rows_full": rows,
        "ablations": ablations,
        "train_minutes": minutes,
        "median_step_s_in_runs": times,
        "step_time": timing,
        "machine": {
            "cpus": os.cpu_count(),
            "load_avg_at_end": os.getloadavg(),
            "wall_minutes": (time.monotonic() - began) / 60,
        },
    }
    (RESULTS / f"{args.output}.json").write_text(json.dumps(finite_or_null(result), indent=1))
    (RESULTS / f"{args.output}.md").write_text(markdown(result))
    log.info("wrote %s", RESULTS / f"{args.output}.json")
    return 0


def base_text(scale: dict) -> str:
    if scale.get("base_init"):
        return f"`{scale['base_init']}`"
    return f"{scale['base_steps']} steps"


def markdown(res: dict) -> str:
    s = res["scale"]
    lines = [
        "# Texture-guided fine-tuning (reduced scale)",
        "",
        f"Regressor `{s['regressor_preset']}`, {s['train_samples']} synthetic training "
        f"hands, base {base_text(s)}, fine-tuning {s['finetune_steps']} steps at "
        f"batch {s['batch_size']}, lambda_tex {s['lambda_tex']}, completer "
        f"`{s['completer']}` (step {s['completer_step']}); {s['heldout_samples']} held-out "
        f"hands (seed {s['heldout_seed']}).",
        "",
        "| variant | subset | PCK@0.05 | PCK@0.10 | PCK@0.15 | PA-MPJPE (mm) |",
        "|---|---|---|---|---|---|",
    ]
    for r in res["rows"] + res["ablations"]:
        name = r["variant"] + (f" {r['texture']}" if "texture" in r else "")
        lines.append(
            f"| {name} | {r['subset']} | {r['pck@0.05']:.3f} | {r['pck@0.10']:.3f} | "
            f"{r['pck@0.15']:.3f} | {r['pa_mpjpe_mm']:.2f} |"
        )
    lines += [
        "",
        "Training-step time (median s, batch as above, this CPU):",
        "",
        "| regressor | without L_tex | with L_tex | extra |",
        "|---|---|---|---|",
    ]
    for p, t in res["step_time"].items():
        lines.append(
            f"| {p} | {t['without_tex_s']:.3f} | {t['with_tex_s']:.3f} | {t['extra_s']:.3f} |"
        )
    m = res["machine"]
    lines += [
        "",
        f"Machine: {m['cpus']} CPUs, load average at the end {m['load_avg_at_end']}, "
        f"wall {m['wall_minutes']:.1f} min.",
        "",
    ]
    return "\n".join(lines)
