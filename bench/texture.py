"""Texture completer benchmark: L1 (0-255) / SSIM on held-out views vs density, baselines,
training-step time, and the layers x embedding table (paper tables, reduced scale).

Held-out set: `SyntheticHands(seed=--heldout-seed)` views and textures (never used in
training: the warm-up trains on seed 0 and monitors seed 1000003). Input = texels that the
item's own view sees (geometric visibility on the ground-truth mesh), colours from its
ground-truth texture, subsampled to 200 / 500 / 1000 / 2000 or all of them; the metric is
over all valid UV texels (seen and unseen) against the full ground truth. Baselines run on
the same samples in the same run. Writes bench/results/texture.json (+ .md) and
texture_examples.png. `--parts` runs a subset (e.g. `table` while a model trains) and merges
it into an existing JSON.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

from bench.machine import timed_runs

DENSITIES: list[int | None] = [200, 500, 1000, 2000, None]
METHODS = ["completer", "mean_texture", "mean_color", "nearest", "inpaint"]
TABLE = [(6, 6), (8, 8), (4, 6), (4, 8), (6, 8), (8, 6)]  # (layers, embedding exponent)
PAPER_TABLE = {(6, 6): (6.25, 0.90), (8, 8): (5.45, 0.90), (4, 6): (5.12, 0.91),
               (4, 8): (4.36, 0.94), (6, 8): (3.77, 0.95), (8, 6): (3.35, 0.95)}  # fmt: skip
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
    parser.add_argument("--parts", default="density,timing,picture,table",
                        help="comma list of density, timing, picture, table")  # fmt: skip
    parser.add_argument("--table-steps", type=int, default=300)
    parser.add_argument("--table-batch", type=int, default=8)
    parser.add_argument("--table-eval", type=int, default=48, help="held-out items for the table")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5, help="timed training steps")
    parser.add_argument("--output", default="bench/results")


def _pool(args, seed: int, count: int):
    from training.texture.samples import cached_pool

    path = Path(args.pool_dir) / f"pool_{seed}_{count}.npz" if args.pool_dir else None
    return cached_pool(path, seed, count)


def predict(model, items, batch: int = 8):
    import torch

    from training.texture.samples import collate

    out = []
    with torch.no_grad():
        for s in range(0, len(items), batch):
            b = collate(items[s:s + batch])
            out += list(model(b["uv"], b["rgb"], b["valid"]).permute(0, 2, 3, 1).numpy())
    return out


def density_rows(args, model, heldout, mean_tex) -> tuple[list[dict], dict]:
    """One row per (density, method), means over the held-out items."""
    import numpy as np
    from tqdm import tqdm

    from handtex.metrics import l1_255, ssim
    from training.texture import baselines
    from training.texture.samples import view_item

    rows, counts = [], {}
    mask = heldout.mask
    for density in DENSITIES:
        rng = np.random.default_rng([args.heldout_seed, density or 0])
        items = [view_item(heldout, i, density, rng) for i in range(len(heldout))]
        counts[str(density or "all")] = float(np.mean([len(it.uv) for it in items]))
        preds = {"completer": predict(model, items)}
        preds["mean_texture"] = [mean_tex] * len(items)
        for name in ("mean_color", "nearest", "inpaint"):
            fn = getattr(baselines, name)
            preds[name] = [fn(it.target_index, it.rgb, mask) for it in items]
        for method in METHODS:
            l1s, ssims = [], []
            for p, it in tqdm(list(zip(preds[method], items, strict=True)),
                              desc=f"{density or 'all'} {method}", leave=False):  # fmt: skip
                l1s.append(l1_255(p, it.texture, mask))
                ssims.append(ssim(p, it.texture, mask))
            rows.append({"visible": density or "all", "method": method,
                         "l1": float(np.mean(l1s)), "ssim": float(np.mean(ssims))})  # fmt: skip
            log.info("%s", rows[-1])
    return rows, counts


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
    return {"params": count_parameters(model), "min_s": times[0],
            "median_s": times[len(times) // 2]}  # fmt: skip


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
            embed_exp=7, attention="torch", decoder_channels=[128, 96, 64, 32, 16]),
    }  # fmt: skip
    result = {"batch": 16, "L": 2000, "threads": args.threads,
              "loadavg_before": os.getloadavg()[0], "steps": {}}  # fmt: skip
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
    eval_items = [view_item(heldout, i, None, None) for i in range(min(args.table_eval,
                                                                        len(heldout)))]  # fmt: skip
    rows = []
    for layers, exp in TABLE:
        torch.manual_seed(0)
        model = TextureCompleter(CompleterConfig(layers=layers, embed_exp=exp))
        opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_lambda(tc))
        t0 = time.perf_counter()
        for step in tqdm(range(tc.steps), desc=f"K={layers} e={exp}", leave=False):
            b = sampler.batch(np.random.default_rng([0, step]), args.table_batch)
            loss = weak_loss(model(b["uv"], b["rgb"], b["valid"]), b["target"], b["mask"],
                             tc.lambda_freq)["loss"]  # fmt: skip
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            opt.step()
            sched.step()
        model.eval()
        preds = predict(model, eval_items)
        m = heldout.mask
        pairs = list(zip(preds, eval_items, strict=True))
        row = {"layers": layers, "embed_exp": exp, "width": 2**exp,
               "params": count_parameters(model), "steps": tc.steps, "batch": args.table_batch,
               "train_s": time.perf_counter() - t0,
               "l1": float(np.mean([l1_255(p, it.texture, m) for p, it in pairs])),
               "ssim": float(np.mean([ssim(p, it.texture, m) for p, it in pairs]))}
        rows.append(row)
        log.info("table %s", row)
    return rows


def picture(args, model, heldout, path: Path) -> None:
    """Rows: held-out items spanning skin tones; columns: GT, then samples / completion for
    200, 1000 and all visible texels."""
    import numpy as np
    from PIL import Image, ImageDraw

    from handtex.uv import texel_centres_uv  # noqa: F401  (convention reference)
    from training.texture.samples import view_item

    mask = heldout.mask
    lum = [(heldout.textures[i][mask].mean()) for i in range(len(heldout))]
    order = np.argsort(lum)
    picks = [int(order[int(q * (len(order) - 1))]) for q in (0.05, 0.35, 0.65, 0.95)]
    cols = [("ground truth", None, None)]
    for d in (200, 1000, None):
        cols += [(f"{d or 'all'} samples", d, "samples"), (f"{d or 'all'}: completion", d, "pred")]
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
                    img = predict(model, [it])[0] * mask[..., None]
            tile = Image.fromarray((np.clip(img, 0, 1) * 255).round().astype(np.uint8))
            canvas.paste(tile, (c * s, r * (s + pad) + pad))
            draw.text((c * s + 4, r * (s + pad) + 3), label, fill="black")
    path.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(path)


def markdown(result: dict) -> str:
    lines = ["# Texture completer benchmark", "",
             "Generated by `python -m bench texture` (see `bench/texture.py`).", "",
             f"Held-out set: {result['meta'].get('heldout', '')}", ""]  # fmt: skip
    if result.get("rows"):
        lines += ["## L1 (0-255, lower is better) / SSIM by number of visible texels", "",
                  "| visible | mean L | " + " | ".join(METHODS) + " | paper (completer) |",
                  "|---|---|" + "---|" * len(METHODS) + "---|"]  # fmt: skip
        by = {(r["visible"], r["method"]): r for r in result["rows"]}
        for d in DENSITIES:
            key = d or "all"
            cells = [f"{by[(key, m)]['l1']:.2f} / {by[(key, m)]['ssim']:.3f}" for m in METHODS]
            paper = PAPER_DENSITY[key]
            n = result["meta"]["mean_samples"][str(key)]
            cells.append(f"{paper[0]} / {paper[1]}")
            lines.append(f"| {key} | {n:.0f} | " + " | ".join(cells) + " |")
        lines.append("")
    if result.get("timing"):
        t = result["timing"]
        head = f"## Training step (batch {t['batch']}, L = {t['L']}, {t['threads']} threads)"
        load = f"{t['loadavg_before']:.1f} / {t['loadavg_after']:.1f}"
        lines += [head, "", f"Load average before/after: {load} "
                  "(the CPU is shared; min is the best estimate of the uncontended cost).", "",
                  "| variant | params | min s | median s |", "|---|---|---|---|"]  # fmt: skip
        for name, v in t["steps"].items():
            lines.append(f"| {name} | {v['params']:,} | {v['min_s']:.3f} | {v['median_s']:.3f} |")
        lines += ["", "Inference, batch 1, by number of samples L (s): " + ", ".join(
            f"L={k}: {v:.3f}" for k, v in t["inference_B1_s"].items()), ""]  # fmt: skip
    if result.get("table"):
        lines += ["## Layers x embedding (reduced scale)", "",
                  f"Each row: {result['table'][0]['steps']} steps at batch "
                  f"{result['table'][0]['batch']} from scratch (the full model: "
                  f"{result['meta'].get('train_steps', '?')} steps at batch 16); held-out L1/SSIM "
                  "with all visible texels. Embedding exponent e: token width d = 2^e.", "",
                  "| layers K | emb. exp e (d) | params | L1 | SSIM | paper L1 / SSIM |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for r in result["table"]:
            p = PAPER_TABLE[(r["layers"], r["embed_exp"])]
            lines.append(f"| {r['layers']} | {r['embed_exp']} ({r['width']}) | {r['params']:,} | "
                         f"{r['l1']:.2f} | {r['ssim']:.3f} | {p[0]} / {p[1]} |")  # fmt: skip
        lines.append("")
        if result["meta"].get("table_note"):
            lines += [f"Scale note: {result['meta']['table_note']}", ""]
    lines += ["## Commands", "", "```", *result["meta"].get("commands", []), "```", ""]
    return "\n".join(lines)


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
    result["meta"]["heldout"] = (f"{len(heldout)} SyntheticHands views/textures, seed "
                                 f"{args.heldout_seed} (reduced scale)")  # fmt: skip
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
        rows, counts = density_rows(args, model, heldout, mean_tex)
        result["rows"], result["meta"]["mean_samples"] = rows, counts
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
