"""Texture completer benchmark: L1 (0-255) / SSIM on held-out views vs density, baselines,
training-step time, and the layers x embedding table (paper tables, reduced scale).

Held-out set: `SyntheticHands(seed=--heldout-seed)` views and textures (never used in
training: the warm-up trains on seed 0 and monitors seed 1000003). Two input sources:
- `gt_texels`: texels that the item's own view sees (geometric visibility on the
  ground-truth mesh), colours from its ground-truth texture;
- `predicted_mesh`: the item's full-image render back-projected through the mesh the
  service predicts for it (`bench.texture_predicted`): shading, registration errors and
  background included, as in the service.
Either is subsampled to 200 / 500 / 1000 / 2000 or all samples. Every method (the completer
and the fills: mean texture, mean colour, nearest, Telea and Navier-Stokes inpainting,
pull-push, all given the same
samples in the same run) keeps the observed texels in its output
(`handtex.observed_texture.keep_observed`, the service's rule), so the comparison is on what
was not seen. Scores against the full ground-truth texture on the seen texels (those the
input samples hit), the unseen ones and all valid texels, and the completer's margin over
each fill. Writes bench/results/texture.json (+ .md) and texture_examples.png. `--parts`
runs a subset (e.g. `table` while a model trains) and merges it into an existing JSON.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from bench.machine import timed_runs

DENSITIES: list[int | None] = [200, 500, 1000, 2000, None]
# inpaint: Telea; navier_stokes and pull_push: `handtex.texture_fill` (issue 23)
BASELINES = ["mean_texture", "mean_color", "nearest", "inpaint", "navier_stokes", "pull_push"]
METHODS = ["completer", *BASELINES]
RAW = "completer_raw"  # the network's output without the kept texels
REGIONS = ("seen", "unseen", "all")
TABLE = [(6, 6), (8, 8), (4, 6), (4, 8), (6, 8), (8, 6)]  # (layers, embedding exponent)
PAPER_TABLE = {(6, 6): (6.25, 0.90), (8, 8): (5.45, 0.90), (4, 6): (5.12, 0.91),
               (4, 8): (4.36, 0.94), (6, 8): (3.77, 0.95), (8, 6): (3.35, 0.95)}  # fmt: skip
SOURCE_NOTES = {
    "gt_texels": "ground-truth texels the item's own view sees (exact UVs, albedo colours)",
    "predicted_mesh": "the render back-projected through the service's predicted mesh "
    "(landmark network in the true box, keypoint regressor, fit)",
}
PAPER_DENSITY = {200: (7.6, 0.85), 500: (6.2, 0.89), 1000: (5.9, 0.89), 2000: (5.4, 0.91),
                 "all": (3.3, 0.95)}  # fmt: skip
log = logging.getLogger("bench.texture")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default="models/texture_completer.pt")
    parser.add_argument("--heldout-seed", type=int, default=2_000_003)
    parser.add_argument("--heldout-count", type=int, default=150)
    parser.add_argument("--train-seed", type=int, default=0, help="pool for the mean texture")
    parser.add_argument("--train-count", type=int, default=1200)
    parser.add_argument("--pool-dir", default="runs/pools")
    parser.add_argument(
        "--engine-preset",
        default="",
        help="synthetic engine preset of the held-out renders and the mean "
        "texture's pool (training.synth.presets; default: the engine's "
        "defaults); pools are cached per preset",
    )
    parser.add_argument(
        "--sources",
        default="gt_texels,predicted_mesh",
        help="comma list of input sources: gt_texels (the view's true texels), "
        "predicted_mesh (back-projected through the service's predicted "
        "mesh; needs --model-dir)",
    )
    parser.add_argument(
        "--model-dir", default="models", help="the service's models, for the predicted meshes"
    )
    parser.add_argument(
        "--parts",
        default="density,timing,picture,table",
        help="comma list of density, timing, picture, table",
    )
    parser.add_argument("--table-steps", type=int, default=300)
    parser.add_argument("--table-batch", type=int, default=8)
    parser.add_argument("--table-eval", type=int, default=48, help="held-out items for the table")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5, help="timed training steps")
    parser.add_argument("--output", default="bench/results")


def _pool(args, seed: int, count: int):
    from training.texture.samples import cached_pool, pool_path

    preset = args.engine_preset
    path = pool_path(args.pool_dir, "pool", seed, count, preset) if args.pool_dir else None
    return cached_pool(path, seed, count, preset=preset)


def predict(model, items, batch: int = 8):
    import torch

    from training.stages.warmup import complete
    from training.texture.samples import collate

    out = []
    with torch.no_grad():
        for s in range(0, len(items), batch):
            b = collate(items[s : s + batch], fill=model.takes_fill)
            out += list(complete(model, b).permute(0, 2, 3, 1).numpy())
    return out


@dataclass
class Case:
    """One method input: `item` (uv/rgb the input samples; target_index/target_rgb the texels
    they hit and their mean colour, what the fills take; texture the ground truth) and the
    samples whose texels every method keeps (`keep_uv`, `keep_rgb`)."""

    item: object
    keep_uv: object
    keep_rgb: object


def gt_cases(heldout, density: int | None, rng) -> list[Case]:
    """Ground-truth texels of each item's own view: inputs and kept texels are the same."""
    from training.texture.samples import view_item

    items = [view_item(heldout, i, density, rng) for i in range(len(heldout))]
    return [Case(it, it.uv, it.rgb) for it in items]


def predicted_cases(heldout, predicted, density: int | None, rng) -> list[Case]:
    """Samples back-projected through the predicted mesh (`bench.texture_predicted`); of the
    `density` samples drawn, those inside the service's kept margin are kept."""
    import numpy as np

    from training.texture.samples import TextureItem, scatter_mean, subset, uv_to_index

    cases = []
    for i in np.flatnonzero(predicted.found):
        uv, rgb, inner = predicted.item(int(i))
        pick = np.arange(len(uv)) if density is None else np.sort(subset(len(uv), density, rng))
        index, mean = scatter_mean(uv_to_index(uv[pick]), rgb[pick])
        texture = heldout.textures[i].astype(np.float32) / 255.0
        item = TextureItem(uv[pick], rgb[pick], index, mean, "predicted_mesh", texture)
        keep = pick[inner[pick]]
        cases.append(Case(item, uv[keep], rgb[keep]))
    return cases


def region_scores(pred, target, mask, seen) -> dict[str, float]:
    """L1 (0-255) and SSIM of `pred` on the seen, unseen and all valid texels.

    SSIM's map is computed once on the whole masked texture (`handtex.metrics`' definition)
    and averaged over each region, so "all" is exactly `handtex.metrics.ssim`; seen = the
    texels the input samples hit, unseen = the other valid ones."""
    import numpy as np

    from handtex.metrics import l1_255, ssim_map

    p, t = pred * mask[..., None], target * mask[..., None]
    maps = [
        ssim_map(p[..., c].astype(np.float64), t[..., c].astype(np.float64))
        for c in range(p.shape[-1])
    ]
    out = {}
    for region, r in (("seen", seen & mask), ("unseen", mask & ~seen), ("all", mask)):
        if not r.any():
            out[f"l1_{region}"] = out[f"ssim_{region}"] = float("nan")
            continue
        out[f"l1_{region}"] = l1_255(pred, target, r)
        out[f"ssim_{region}"] = float(np.mean([m[r].mean() for m in maps]))
    return out


def density_rows(args, model, heldout, mean_tex, predicted=None) -> tuple[list[dict], dict]:
    """One row per (source, density, method): means over the held-out items of L1 and SSIM
    on seen / unseen / all texels. Every method's output keeps the observed texels
    (`handtex.observed_texture.keep_observed`, as the service does), so the methods differ
    only where nothing was seen and at the blended border; `completer_raw` is the network's
    output without them, for reference."""
    import numpy as np
    from tqdm import tqdm

    from handtex import texture_fill
    from handtex.observed_texture import keep_observed
    from training.texture import baselines

    rows, counts = [], {}
    mask = heldout.mask
    sources = {"gt_texels": lambda d, rng: gt_cases(heldout, d, rng)}
    if predicted is not None:
        sources["predicted_mesh"] = lambda d, rng: predicted_cases(heldout, predicted, d, rng)
    for source, make in sources.items():
        for density in DENSITIES:
            key = density or "all"
            cases = make(density, np.random.default_rng([args.heldout_seed, density or 0]))
            counts[f"{source}/{key}"] = float(np.mean([len(c.item.uv) for c in cases]))
            items = [c.item for c in cases]
            raw = {"completer": predict(model, items), "mean_texture": [mean_tex] * len(items)}
            for name in BASELINES[1:]:
                fn = getattr(baselines, name, None) or getattr(texture_fill, name)
                raw[name] = [fn(it.target_index, it.target_rgb, mask) for it in items]
            scores = {m: [] for m in [*METHODS, RAW]}
            for j, case in enumerate(tqdm(cases, desc=f"{source} {key}", leave=False)):
                it = case.item
                seen = np.zeros(mask.size, bool)
                seen[it.target_index] = True
                seen = seen.reshape(mask.shape)
                scores[RAW].append(region_scores(raw["completer"][j], it.texture, mask, seen))
                for method in METHODS:
                    kept = keep_observed(raw[method][j], case.keep_uv, case.keep_rgb, mask)
                    scores[method].append(region_scores(kept, it.texture, mask, seen))
            for method, per in scores.items():
                row = {"source": source, "visible": key, "method": method, "items": len(per)}
                row.update({k: float(np.nanmean([s[k] for s in per])) for k in per[0]})
                row["l1"], row["ssim"] = row["l1_all"], row["ssim_all"]
                rows.append(row)
                log.info("%s", row)
    return rows, counts


def margins(rows: list[dict]) -> list[dict]:
    """Completer minus each baseline per (source, density, region): L1 margin = baseline's L1
    - completer's (positive: the completer is better), SSIM margin = completer's - baseline's."""
    by = {(r["source"], r["visible"], r["method"]): r for r in rows}
    out = []
    for (source, key, method), r in by.items():
        if method not in BASELINES:
            continue
        c = by[(source, key, "completer")]
        row = {"source": source, "visible": key, "baseline": method}
        for region in REGIONS:
            row[f"l1_{region}"] = r[f"l1_{region}"] - c[f"l1_{region}"]
            row[f"ssim_{region}"] = c[f"ssim_{region}"] - r[f"ssim_{region}"]
        out.append(row)
    return out


def step_time(config, batch: int, length: int, repeats: int) -> dict:
    """Training-step wall time (forward, weak loss, backward, AdamW) on random inputs."""
    import torch

    from training.texture.completer import TextureCompleter, count_parameters
    from training.texture.losses import weak_loss

    torch.manual_seed(0)
    model = TextureCompleter(config)
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    uv, rgb = torch.rand(batch, length, 2), torch.rand(batch, length, 3)
    valid = torch.ones(batch, length, dtype=torch.bool)
    target = torch.rand(batch, 3, 224, 224)
    mask = (torch.rand(batch, 1, 224, 224) > 0.5).float()

    def step() -> None:
        loss = weak_loss(model(uv, rgb, valid), target, mask, 0.5)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    # One untimed step first: it warms up allocators and kernels.
    times = sorted(ms / 1000.0 for ms in timed_runs(step, repeats, warmup=1))
    return {
        "params": count_parameters(model),
        "min_s": times[0],
        "median_s": times[len(times) // 2],
    }


def inference_time(model, lengths: list[int]) -> dict:
    import torch

    out = {}
    with torch.no_grad():
        for n in lengths:
            uv, rgb = torch.rand(1, n, 2), torch.rand(1, n, 3)
            valid = torch.ones(1, n, dtype=torch.bool)
            out[str(n)] = min(timed_runs(lambda: model(uv, rgb, valid), 3, warmup=1)) / 1000.0  # noqa: B023
    return out


def timing(args, model) -> dict:
    from training.texture.completer import CompleterConfig

    cfg = model.config
    variants = {
        "default (shared_kv)": cfg,
        "same size, nn.TransformerDecoder": CompleterConfig(**{**vars(cfg), "attention": "torch"}),
        "naive reference: d=128, nn.TransformerDecoder": CompleterConfig(
            embed_exp=7, attention="torch", decoder_channels=[128, 96, 64, 32, 16]
        ),
    }
    result = {
        "batch": 16,
        "L": 2000,
        "threads": args.threads,
        "loadavg_before": os.getloadavg()[0],
        "steps": {},
    }
    for name, c in variants.items():
        result["steps"][name] = step_time(c, 16, 2000, args.repeats)
        log.info("step time %s: %s", name, result["steps"][name])
    result["loadavg_after"] = os.getloadavg()[0]
    result["inference_B1_s"] = inference_time(model, [1000, 5000, 20000, 50000])
    return result


def table(args, train_pool, heldout) -> list[dict]:
    """Layers x embedding: short trainings (same data, loss and schedule shape per row)."""
    import numpy as np
    import torch
    from tqdm import tqdm

    from handtex.metrics import l1_255, ssim
    from training.stages.warmup import TrainConfig, lr_lambda
    from training.texture.completer import CompleterConfig, TextureCompleter, count_parameters
    from training.texture.losses import weak_loss
    from training.texture.samples import SampleConfig, WarmupSampler, view_item

    sampler = WarmupSampler(train_pool, SampleConfig(max_samples=3000))
    tc = TrainConfig(steps=args.table_steps, warmup_steps=min(50, args.table_steps // 5))
    eval_items = [
        view_item(heldout, i, None, None) for i in range(min(args.table_eval, len(heldout)))
    ]
    rows = []
    for layers, exp in TABLE:
        torch.manual_seed(0)
        model = TextureCompleter(CompleterConfig(layers=layers, embed_exp=exp))
        opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_lambda(tc))
        t0 = time.perf_counter()
        for step in tqdm(range(tc.steps), desc=f"K={layers} e={exp}", leave=False):
            b = sampler.batch(np.random.default_rng([0, step]), args.table_batch)
            loss = weak_loss(
                model(b["uv"], b["rgb"], b["valid"]), b["target"], b["mask"], tc.lambda_freq
            )["loss"]
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            opt.step()
            sched.step()
        model.eval()
        preds = predict(model, eval_items)
        m = heldout.mask
        pairs = list(zip(preds, eval_items, strict=True))
        row = {
            "layers": layers,
            "embed_exp": exp,
            "width": 2**exp,
            "params": count_parameters(model),
            "steps": tc.steps,
            "batch": args.table_batch,
            "train_s": time.perf_counter() - t0,
            "l1": float(np.mean([l1_255(p, it.texture, m) for p, it in pairs])),
            "ssim": float(np.mean([ssim(p, it.texture, m) for p, it in pairs])),
        }
        rows.append(row)
        log.info("table %s", row)
    return rows


def picture(args, model, heldout, path: Path) -> None:
    """Rows: held-out items spanning skin tones; columns: GT, then samples / completion (the
    observed texels kept) for 200, 1000 and all visible texels."""
    import numpy as np
    from PIL import Image, ImageDraw

    from handtex.observed_texture import keep_observed
    from training.texture.samples import view_item

    mask = heldout.mask
    lum = [(heldout.textures[i][mask].mean()) for i in range(len(heldout))]
    order = np.argsort(lum)
    picks = [int(order[int(q * (len(order) - 1))]) for q in (0.05, 0.35, 0.65, 0.95)]
    cols = [("ground truth", None, None)]
    for d in (200, 1000, None):
        cols += [(f"{d or 'all'} samples", d, "samples"), (f"{d or 'all'}: completed", d, "pred")]
    s, pad = 224, 18
    canvas = Image.new("RGB", (len(cols) * s, len(picks) * (s + pad)), "white")
    draw = ImageDraw.Draw(canvas)
    for r, i in enumerate(picks):
        gt = heldout.textures[i].astype(np.float32) / 255.0
        for c, (label, d, kind) in enumerate(cols):
            if kind is None:
                img = gt
            else:
                it = view_item(heldout, i, d, np.random.default_rng([args.heldout_seed, d or 0, i]))
                if kind == "samples":
                    flat = np.full((s * s, 3), 0.5, np.float32)  # grey = not sampled
                    flat[it.target_index] = it.rgb
                    img = flat.reshape(s, s, 3)
                else:
                    img = (
                        keep_observed(predict(model, [it])[0], it.uv, it.rgb, mask)
                        * mask[..., None]
                    )
            tile = Image.fromarray((np.clip(img, 0, 1) * 255).round().astype(np.uint8))
            canvas.paste(tile, (c * s, r * (s + pad) + pad))
            draw.text((c * s + 4, r * (s + pad) + 3), label, fill="black")
    path.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(path)


def density_markdown(result: dict) -> list[str]:
    """Per source: L1 / SSIM tables on all, unseen and seen texels, then the margins."""
    lines = []
    by = {(r.get("source", "gt_texels"), r["visible"], r["method"]): r for r in result["rows"]}
    counts = result["meta"]["mean_samples"]
    for source in dict.fromkeys(r.get("source", "gt_texels") for r in result["rows"]):
        lines += [f"## {source}: {SOURCE_NOTES[source]}", ""]
        if source == "predicted_mesh" and result["meta"].get("predicted"):
            lines += [result["meta"]["predicted"], ""]
        methods = [*METHODS, RAW]
        for region in ("all", "unseen", "seen"):
            lines += [
                f"### L1 (0-255, lower is better) / SSIM on {region} texels",
                "",
                "| visible | mean L | " + " | ".join(methods) + " | paper (completer) |",
                "|---|---|" + "---|" * len(methods) + "---|",
            ]
            for d in DENSITIES:
                key = d or "all"
                cells = [
                    f"{by[(source, key, m)][f'l1_{region}']:.2f} / "
                    f"{by[(source, key, m)][f'ssim_{region}']:.3f}"
                    for m in methods
                ]
                paper = PAPER_DENSITY[key]
                cells.append(f"{paper[0]} / {paper[1]}" if region == "all" else "")
                n = counts[f"{source}/{key}"]
                lines.append(f"| {key} | {n:.0f} | " + " | ".join(cells) + " |")
            lines.append("")
        lines += [
            "### Margins of the completer over each baseline",
            "",
            "L1: baseline - completer; SSIM: completer - baseline; positive = the completer "
            "is better. Cells: all texels L1 / SSIM; unseen texels L1 / SSIM.",
            "",
            "| visible | " + " | ".join(BASELINES) + " |",
            "|---|" + "---|" * len(BASELINES),
        ]
        marg = {
            (m["visible"], m["baseline"]): m for m in result["margins"] if m["source"] == source
        }
        for d in DENSITIES:
            key = d or "all"
            cells = [
                f"{marg[(key, b)]['l1_all']:+.2f} / {marg[(key, b)]['ssim_all']:+.3f}; "
                f"{marg[(key, b)]['l1_unseen']:+.2f} / {marg[(key, b)]['ssim_unseen']:+.3f}"
                for b in BASELINES
            ]
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def markdown(result: dict) -> str:
    lines = [
        "# Texture completer benchmark",
        "",
        "Generated by `python -m bench texture` (see `bench/texture.py`).",
        "",
        f"Held-out set: {result['meta'].get('heldout', '')}",
        "",
    ]
    if result.get("rows"):
        lines += density_markdown(result)
    if result.get("timing"):
        t = result["timing"]
        head = f"## Training step (batch {t['batch']}, L = {t['L']}, {t['threads']} threads)"
        load = f"{t['loadavg_before']:.1f} / {t['loadavg_after']:.1f}"
        lines += [
            head,
            "",
            f"Load average before/after: {load} "
            "(the CPU is shared; min is the best estimate of the uncontended cost).",
            "",
            "| variant | params | min s | median s |",
            "|---|---|---|---|",
        ]
        for name, v in t["steps"].items():
            lines.append(f"| {name} | {v['params']:,} | {v['min_s']:.3f} | {v['median_s']:.3f} |")
        lines += [
            "",
            "Inference, batch 1, by number of samples L (s): "
            + ", ".join(f"L={k}: {v:.3f}" for k, v in t["inference_B1_s"].items()),
            "",
        ]
    if result.get("table"):
        lines += [
            "## Layers x embedding (reduced scale)",
            "",
            f"Each row: {result['table'][0]['steps']} steps at batch "
            f"{result['table'][0]['batch']} from scratch (the full model: "
            f"{result['meta'].get('train_steps', '?')} steps at batch 16); held-out L1/SSIM "
            "with all visible texels. Embedding exponent e: token width d = 2^e.",
            "",
            "| layers K | emb. exp e (d) | params | L1 | SSIM | paper L1 / SSIM |",
            "|---|---|---|---|---|---|",
        ]
        for r in result["table"]:
            p = PAPER_TABLE[(r["layers"], r["embed_exp"])]
            lines.append(
                f"| {r['layers']} | {r['embed_exp']} ({r['width']}) | {r['params']:,} | "
                f"{r['l1']:.2f} | {r['ssim']:.3f} | {p[0]} / {p[1]} |"
            )
        lines.append("")
        if result["meta"].get("table_note"):
            lines += [f"Scale note: {result['meta']['table_note']}", ""]
    lines += ["## Commands", "", "```", *result["meta"].get("commands", []), "```", ""]
    return "\n".join(lines)


def predicted_samples(args, heldout):
    from bench.texture_predicted import cached
    from training.texture.samples import pool_path

    seed, count, preset = args.heldout_seed, args.heldout_count, args.engine_preset
    path = pool_path(args.pool_dir, "predicted", seed, count, preset) if args.pool_dir else None
    return cached(path, seed, count, args.model_dir, args.threads, heldout.textures, preset)


def predicted_note(predicted) -> str:
    """How good the predicted meshes were, and the lighting floor, for the report."""
    import numpy as np

    found = predicted.found
    return (
        f"Predicted meshes: {int(found.sum())} of {len(found)} renders got one; fitted "
        f"keypoints PCK@0.10 median {np.nanmedian(predicted.pck10):.2f} (mean "
        f"{np.nanmean(predicted.pck10):.2f}); share of samples on the true hand median "
        f"{np.nanmedian(predicted.on_hand):.2f} (mean {np.nanmean(predicted.on_hand):.2f}). "
        "Through the true mesh, the render's colours are already "
        f"{np.nanmean(predicted.shading_l1):.1f} L1 from the albedo on the texels they hit "
        "(its lighting): every texel kept from the photo starts that far from the ground "
        "truth, whatever the method."
    )


def run(args: argparse.Namespace) -> int:
    fmt = "%(asctime)s %(levelname)s %(name)s: %(message)s"
    logging.basicConfig(level=logging.INFO, format=fmt)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import torch

    from training.stages.warmup import load_completer
    from training.texture.baselines import mean_texture

    torch.set_num_threads(args.threads)
    parts = set(args.parts.split(","))
    out_dir = Path(args.output)
    json_path = out_dir / "texture.json"
    result = json.loads(json_path.read_text()) if json_path.exists() else {}
    result.setdefault("meta", {})
    heldout = _pool(args, args.heldout_seed, args.heldout_count)
    result["meta"]["heldout"] = (
        f"{len(heldout)} SyntheticHands views/textures, seed "
        f"{args.heldout_seed}, engine {heldout.engine} "
        "(reduced scale)"
    )
    commands = result["meta"].setdefault("commands", [])
    cmd = "python -m bench " + " ".join(sys.argv[1:])  # the exact invocation
    if cmd not in commands:
        commands.append(cmd)
    needs_model = parts & {"density", "timing", "picture"}
    model = load_completer(args.model) if needs_model else None
    if model is not None:
        state = torch.load(args.model, map_location="cpu", weights_only=False)
        result["meta"]["model"] = args.model
        result["meta"]["train_steps"] = state.get("step")
    if "density" in parts or "table" in parts:
        train_pool = _pool(args, args.train_seed, args.train_count)
    if "density" in parts:
        mean_tex = mean_texture(train_pool.textures, train_pool.mask)
        predicted = None
        if "predicted_mesh" in args.sources.split(","):
            predicted = predicted_samples(args, heldout)
            if predicted.engine != heldout.engine:  # its textures come from the held-out pool
                raise SystemExit(
                    f"predicted samples ({predicted.engine}) and held-out pool "
                    f"({heldout.engine}) come from different renders"
                )
            result["meta"]["predicted"] = predicted_note(predicted)
        rows, counts = density_rows(args, model, heldout, mean_tex, predicted)
        result["rows"], result["meta"]["mean_samples"] = rows, counts
        result["margins"] = margins(rows)
    if "timing" in parts:
        result["timing"] = timing(args, model)
    if "picture" in parts:
        picture(args, model, heldout, out_dir / "texture_examples.png")
    if "table" in parts:
        result["table"] = table(args, train_pool, heldout)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(result, indent=1))
    (out_dir / "texture.md").write_text(markdown(result))
    log.info("wrote %s and texture.md", json_path)
    return 0
