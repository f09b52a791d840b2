"""`evaluate` stage: HaMeR's 2D protocol and FreiHAND's 3D protocol on held-out hands.

2D (HaMeR/HInt): PCK at 0.05 / 0.10 / 0.15 x the hand box's longer side, over keypoints with
confidence > 0.5, averaged per joint (`handtex.pose_metrics.pck`), for All, Visible and
Occluded keypoints (`keypoint_visible`). The box is the ground-truth keypoints' box in crop
pixels (confident keypoints), the same normaliser for synthetic crops and HaMeR `.npz` crops.
3D (FreiHAND): PA-MPJPE on the 21 keypoints, PA-MPVPE on the vertices, F@5mm and F@15mm,
all after Procrustes alignment, in mm; only where the ground truth has them (3D keypoints
with full confidence; vertices of the same topology).
Data: the synthetic held-out stream (`heldout_seed`, used by no training stage) by default,
plus every HaMeR evaluation `.npz` in `npz`. Writes `metrics.json` in the stage dir.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from handtex.pose_metrics import f_score, pa_mpjpe, pck
from training.data.sample import HandSample

log = logging.getLogger(__name__)

THRESHOLDS = (0.05, 0.10, 0.15)
SUBSETS = ("all", "visible", "occluded")
HELDOUT_SEED = 2_000_003  # never a training seed (warm-up uses 0 and 1_000_003, base 0)


@dataclass
class EvalSet:
    """A HaMeR evaluation file: `npz` and the folder its image names are relative to."""

    name: str = ""
    npz: str = ""
    image_root: str = ""


@dataclass
class Config:
    """The `evaluate` section: which regressor ("finetune" / "base": that stage's output next
    to this one, a path, or "mean:<preset>": an untrained regressor of that preset, whose
    head starts at the mean hand and camera (HaMeR's read-out init), i.e. the floor a
    trained model has to beat), the synthetic held-out set (seed, count; count 0 skips it), HaMeR
    `.npz` sets, batch size and threads."""

    seed: int = 0
    regressor: str = "finetune"
    heldout_seed: int = HELDOUT_SEED
    heldout_count: int = 64
    npz: list[EvalSet] = field(default_factory=list)
    batch_size: int = 16
    threads: int = 2


def keypoint_box_side(kp: np.ndarray) -> np.ndarray:
    """(N, K, 3) keypoints + confidence -> (N,) longer side of the confident keypoints' box."""
    conf = kp[..., 2] > 0.5
    big = np.where(conf[..., None], kp[..., :2], np.nan)
    side = np.nanmax(big, 1) - np.nanmin(big, 1)
    return np.nan_to_num(np.max(side, 1), nan=1.0).clip(min=1.0)


@torch.no_grad()
def predict(
    model, samples: Iterable[HandSample], batch_size: int = 16, total: int | None = None
) -> dict[str, list[np.ndarray]]:
    """Run the regressor over samples; per-sample predictions and ground truth as arrays."""
    model.eval()
    rows: dict[str, list] = {
        k: [] for k in ("kp2d", "gt2d", "visible", "joints", "gt3d", "verts", "gt_verts")
    }
    chunk: list[HandSample] = []

    def flush() -> None:
        out = model(torch.from_numpy(np.stack([s.image for s in chunk])))
        for i, s in enumerate(chunk):
            rows["kp2d"].append(out.keypoints_2d[i].numpy())
            rows["gt2d"].append(s.keypoints_2d)
            rows["visible"].append(s.keypoint_visible)
            rows["joints"].append(out.joints[i].numpy())
            rows["gt3d"].append(s.keypoints_3d)
            rows["verts"].append(out.vertices[i].numpy())
            rows["gt_verts"].append(s.vertices)
        chunk.clear()

    for s in tqdm(samples, total=total, desc="evaluate", leave=False):
        chunk.append(s)
        if len(chunk) == batch_size:
            flush()
    if chunk:
        flush()
    return rows


def pose_metrics(rows: dict[str, list[np.ndarray]]) -> list[dict[str, float | str]]:
    """Rows {"subset", "pck@0.05", "pck@0.10", "pck@0.15", "pa_mpjpe_mm", "pa_mpvpe_mm",
    "f@5mm", "f@15mm", "count"} for All / Visible / Occluded (3D metrics are whole-hand, the
    same in every row; NaN where no ground truth)."""
    kp2d, gt2d = np.stack(rows["kp2d"]), np.stack(rows["gt2d"])
    visible = np.stack(rows["visible"])
    norm = keypoint_box_side(gt2d)
    gt3d = np.stack(rows["gt3d"])
    full3d = (gt3d[..., 3] > 0.5).all(1)
    three = {
        "pa_mpjpe_mm": float("nan"),
        "pa_mpvpe_mm": float("nan"),
        "f@5mm": float("nan"),
        "f@15mm": float("nan"),
    }
    if full3d.any():
        three["pa_mpjpe_mm"] = 1000 * float(
            pa_mpjpe(np.stack(rows["joints"])[full3d], gt3d[full3d, :, :3]).mean()
        )
    have = [
        i
        for i, g in enumerate(rows["gt_verts"])
        if g is not None and g.shape == rows["verts"][i].shape
    ]
    if have:
        pv = np.stack([rows["verts"][i] for i in have])
        gv = np.stack([rows["gt_verts"][i] for i in have])
        three["pa_mpvpe_mm"] = 1000 * float(pa_mpjpe(pv, gv).mean())
        three["f@5mm"] = float(f_score(pv, gv, 0.005).mean())
        three["f@15mm"] = float(f_score(pv, gv, 0.015).mean())
    out = []
    for subset, select in (("all", None), ("visible", visible), ("occluded", ~visible)):
        scores = pck(kp2d, gt2d[..., :2], gt2d[..., 2], norm, THRESHOLDS, select)
        row = {
            "subset": subset,
            **{f"pck@{t:.2f}": scores[t] for t in THRESHOLDS},
            **three,
            "count": int(((gt2d[..., 2] > 0.5) & (True if select is None else select)).sum()),
        }
        out.append(row)
    return out


def finite_or_null(obj):
    """NaN (no qualifying keypoint / no ground truth) as JSON null, recursively."""
    if isinstance(obj, float) and obj != obj:
        return None
    if isinstance(obj, dict):
        return {k: finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [finite_or_null(v) for v in obj]
    return obj


def heldout_samples(seed: int, count: int):
    """The synthetic held-out set (`SyntheticHands` at its default config)."""
    from training.synth.engine import SynthConfig, SyntheticHands

    ds = SyntheticHands(SynthConfig(count=count), seed)
    return (ds[i] for i in range(count))


def resolve_regressor(value: str, run_dir: Path) -> Path:
    if value in ("base", "finetune"):
        return run_dir.parent / value / "regressor.pt"
    return Path(value)


def run(cfg: Config, run_dir: Path) -> dict[str, float]:
    """Evaluate; writes run_dir/metrics.json ({set: [rows]}) and returns flat metrics."""
    from training.regressor_loop import load_regressor

    if int(os.environ.get("RANK", "0")) != 0:  # under torchrun, rank 0 evaluates alone
        return {}
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    if cfg.regressor.startswith("mean:"):
        from training.models.regressor import Regressor

        torch.manual_seed(cfg.seed)
        model = Regressor(cfg.regressor.removeprefix("mean:")).eval()
    else:
        model = load_regressor(resolve_regressor(cfg.regressor, run_dir))
    results: dict[str, list] = {}
    if cfg.heldout_count > 0:
        rows = predict(
            model,
            heldout_samples(cfg.heldout_seed, cfg.heldout_count),
            cfg.batch_size,
            cfg.heldout_count,
        )
        results["synthetic"] = pose_metrics(rows)
    for es in cfg.npz:
        from training.data.hamer_eval import HamerEvalDataset

        ds = HamerEvalDataset(es.npz, es.image_root)
        name = es.name or Path(es.npz).stem
        results[name] = pose_metrics(
            predict(model, (ds[i] for i in range(len(ds))), cfg.batch_size, len(ds))
        )
    (run_dir / "metrics.json").write_text(json.dumps(finite_or_null(results), indent=1))
    flat = {
        f"{name}/{r['subset']}/{k}": v
        for name, rows in results.items()
        for r in rows
        for k, v in r.items()
        if k not in ("subset", "count")
    }
    for name, rows in results.items():
        for r in rows:
            log.info(
                "%s %-8s PCK@.05/.10/.15 %.3f %.3f %.3f  PA-MPJPE %.1f mm",
                name,
                r["subset"],
                r["pck@0.05"],
                r["pck@0.10"],
                r["pck@0.15"],
                r["pa_mpjpe_mm"],
            )
    return flat
