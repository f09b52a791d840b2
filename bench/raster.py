"""Torch renderer speed: rasterize + interpolate + texture (and + antialias), forward and backward.

Renders the committed hand asset (or, without it, an UV sphere of similar size) at 224 x 224
under a HaMeR-like camera placed so that the hand covers about 40% of the image, for each batch
size, and writes the median of several timed runs, with the machine description, to
bench/results/raster.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bench.machine import machine_info, timed_runs

if TYPE_CHECKING:  # torch is imported lazily so that `--help` stays instant
    import torch

RESULTS = Path(__file__).resolve().parent / "results"
IMAGE = 224
# HaMeR's crop focal length (5000 px for a 256 px crop), rescaled to our 224 px image.
FOCAL = 5000.0 * IMAGE / 256


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 16], help="batch sizes")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per measurement")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs first")
    parser.add_argument("--coverage", type=float, default=0.4, help="target image coverage")
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads; None keeps torch's default (all cores)",
    )
    parser.add_argument(
        "--cull-backfaces", action="store_true", help="rasterize with backface culling"
    )
    parser.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    parser.add_argument(
        "--output", type=Path, default=RESULTS / "raster.json", help="JSON file to write"
    )


def load_mesh() -> tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(label, vertices, faces, uvs, faces_uv): the hand asset, else a similar-sized sphere."""
    from handtex.assets.format import ASSET_DIR, DEFAULT_ASSET, load_asset

    if (ASSET_DIR / f"{DEFAULT_ASSET}.npz").exists():
        asset = load_asset()
        # Rest pose has the palm facing -y; turn it towards the camera (-z in OpenCV).
        rot_x90 = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
        verts = asset.vertices.astype(np.float64) @ rot_x90.T
        return f"asset:{asset.name}", verts, asset.faces, asset.uvs, asset.faces_uv
    verts, faces = _uv_sphere()  # 3120 faces, about the hand's 3196
    verts = verts * np.array([0.09, 0.05, 0.02])
    uvs = (verts[:, :2] - verts[:, :2].min(0)) / np.ptp(verts[:, :2], 0)
    return "fallback:uv_sphere", verts, faces, uvs, faces


def _uv_sphere(rings: int = 40, segments: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Latitude-longitude unit sphere, faces CCW from outside (40 x 40: 1562 V, 3120 F)."""
    theta = np.pi * np.arange(1, rings) / rings  # polar angle of the inner rings
    phi = 2 * np.pi * np.arange(segments) / segments
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    z = np.broadcast_to(ct, (rings - 1, segments))
    ring = np.stack([st * np.cos(phi), st * np.sin(phi), z], -1)
    verts = np.concatenate([[[0, 0, 1.0]], ring.reshape(-1, 3), [[0, 0, -1.0]]])
    idx = 1 + np.arange((rings - 1) * segments).reshape(rings - 1, segments)
    nxt = np.roll(idx, -1, axis=1)
    quads_a = np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3)
    top = np.stack([np.zeros(segments, int), idx[0], nxt[0]], -1)
    bottom = np.stack([np.full(segments, len(verts) - 1), nxt[-1], idx[-1]], -1)
    return verts, np.concatenate([top, quads_a, quads_b, bottom])


def place_camera(verts: np.ndarray, faces: np.ndarray, coverage: float) -> np.ndarray:
    """Centre the mesh on the optical axis and pick its depth for the target image coverage."""
    from handtex import raster

    k = np.array([[FOCAL, 0, IMAGE / 2], [0, FOCAL, IMAGE / 2], [0, 0, 1.0]])
    centred = verts - (verts.min(0) + verts.max(0)) / 2
    lo, hi = 0.05, 50.0
    for _ in range(30):  # coverage falls monotonically with depth: bisect it
        depth = np.sqrt(lo * hi)
        frags = raster.rasterize(raster.project(centred + [0, 0, depth], k), faces, (IMAGE, IMAGE))
        lo, hi = (depth, hi) if frags.mask.mean() > coverage else (lo, depth)
    return centred + [0, 0, np.sqrt(lo * hi)]


def _median_ms(fn: Callable[[], None], repeats: int, warmup: int) -> tuple[float, list[float]]:
    runs = timed_runs(fn, repeats, warmup)
    return statistics.median(runs), [round(r, 2) for r in runs]


def _render(
    verts: torch.Tensor,
    k: torch.Tensor,
    faces: torch.Tensor,
    uv_corners: torch.Tensor,
    tex: torch.Tensor,
    neighbours: torch.Tensor | None,
    *,
    backward: bool,
    cull: bool,
    sync: Callable[[], None],
) -> None:
    """One timed call of the composed renderer (antialiased when `neighbours` is given):
    verts (B, V, 3) camera frame, uv_corners (1, F, 3, 2), tex (B, 3, 224, 224)."""
    import torch

    from training.render import antialias, interpolate, project, rasterize, texture

    with torch.set_grad_enabled(backward):
        v = verts.clone().requires_grad_(backward)
        screen = project(v, k)
        frags = rasterize(screen, faces, (IMAGE, IMAGE), cull_backfaces=cull)
        uv = interpolate(uv_corners, frags.face_id, frags.bary)
        rgb = texture(tex, uv, frags.mask)
        if neighbours is not None:
            rgb = antialias(rgb, frags.face_id, frags.depth, screen, faces, neighbours)
        if backward:
            rgb.mean().backward()
    sync()


def run(args: argparse.Namespace) -> int:
    import torch

    from training.render import edge_neighbours, project, rasterize

    if args.threads:
        torch.set_num_threads(args.threads)
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    device = torch.device(args.device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    label, verts_np, faces_np, uvs_np, faces_uv_np = load_mesh()
    placed = place_camera(verts_np, faces_np, args.coverage)
    k = torch.tensor([[FOCAL, 0, IMAGE / 2], [0, FOCAL, IMAGE / 2], [0, 0, 1.0]], device=device)
    faces = torch.as_tensor(faces_np, dtype=torch.long, device=device)
    uv_corners = torch.as_tensor(uvs_np, dtype=torch.float32, device=device)[
        torch.as_tensor(faces_uv_np, dtype=torch.long, device=device)
    ][None]
    neighbours = edge_neighbours(faces)
    gen = torch.Generator().manual_seed(0)
    results, coverages = [], {}
    for batch in args.batch:
        base = torch.as_tensor(placed, dtype=torch.float32)
        # Different small poses per image, as in a training batch.
        angle = 0.15 * torch.randn(batch, generator=gen)
        cos, sin = torch.cos(angle), torch.sin(angle)
        rot = torch.zeros(batch, 3, 3)
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = cos, -sin, sin, cos
        rot[:, 2, 2] = 1.0
        shift = 4.0 / FOCAL * torch.randn(batch, 1, 3, generator=gen) * base[:, 2].mean()  # ~4 px
        centre = base.mean(0)
        verts = ((base - centre) @ rot.transpose(1, 2) + centre + shift).to(device)
        tex = torch.rand(batch, 3, IMAGE, IMAGE, generator=gen).to(device)

        with torch.no_grad():
            mask = rasterize(project(verts, k), faces, (IMAGE, IMAGE)).mask
        coverages[batch] = float(mask.float().mean())
        for aa in (False, True):
            pipeline = "rasterize+interpolate+texture" + ("+antialias" if aa else "")
            scene = (verts, k, faces, uv_corners, tex, neighbours if aa else None)
            for stage, backward in (("forward", False), ("forward+backward", True)):
                median, runs = _median_ms(
                    lambda s=scene, b=backward: _render(
                        *s, backward=b, cull=args.cull_backfaces, sync=sync
                    ),
                    args.repeats,
                    args.warmup,
                )
                results.append(
                    {
                        "batch": batch,
                        "pipeline": pipeline,
                        "stage": stage,
                        "median_ms": round(median, 2),
                        "min_ms": min(runs),
                        "runs_ms": runs,
                    }
                )
                print(f"batch {batch:3d}  {pipeline:40s} {stage:17s} {median:8.1f} ms")
    report = {
        "benchmark": "raster",
        "mesh": {"source": label, "vertices": len(verts_np), "faces": len(faces_np)},
        "image": [IMAGE, IMAGE],
        "camera": {"focal_px": FOCAL, "depth_m": round(float(placed[:, 2].mean()), 4)},
        "coverage": {str(b): round(c, 3) for b, c in coverages.items()},
        "dtype": "float32",
        "cull_backfaces": args.cull_backfaces,
        "device": str(device),
        "repeats": args.repeats,
        "machine": machine_info(),
        "results": results,
    }
    busy = max(load_before, report["machine"].get("loadavg_1_5_15", [0.0])[0])
    if busy > 0.5 * (os.cpu_count() or 1):
        # Other processes shared the cores: say so in the file rather than publish bad numbers.
        report["warning"] = f"1-minute load average reached {busy:.1f}; timings are inflated"
        print(f"warning: {report['warning']}")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.output}")
    return 0
