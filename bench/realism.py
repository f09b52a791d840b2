"""Render realism, measured by a real-photo hand network: MediaPipe's landmarks on renders.

MediaPipe's hand landmark network was trained on real photos; the closer our renders are to
photos, the better it reads them. For each engine configuration (`training.synth.presets`,
one row per ablation step, then the named variants beside the default such as held objects),
`--count` held-out full-image renders (`SyntheticHands.full_image`
of seed `REALISM_SEED`, which no training uses) go through the front end's given-box path
(`HandFrontEnd.landmarks_in_box`, the box tight around the true keypoints, exactly as for the
annotated real photos). Every other render is mirrored into a left hand (the engine makes
right hands), so handedness is scored on both sides. Per configuration:

- PCK@0.05/0.10/0.15 against the render's true keypoints (all 21, HaMeR's protocol: threshold
  x the keypoint box's longer side, `bench.real.pck_table`), for the default crop search and
  for one plain pass (the raw network, without the front end's test-time search);
- PCK@0.10 against the true keypoints moved onto MediaPipe's joint definitions: our asset's
  wrist and knuckles are bone heads, MediaPipe's (and annotators') sit elsewhere (the wrist
  about 1 cm towards the fingers); the per-keypoint hand-frame offset is fitted by least
  squares on well-read renders of a separate seed (`CALIBRATION_SEED`, `--calibration`),
  so it is a property of the definitions, never of the renders scored;
- presence: median and the 10/50/90 % quantiles; the share above MediaPipe's threshold;
- handedness accuracy (the network's side, for the photo as given, against the true side);
- a contact sheet `bench/results/realism_<config>.png` (synthetic, committed): true keypoints
  white, the network's coloured, presence under each tile.

Beside them the same figures on `--real-root` (the annotated hands of
`../shared/realhands-dev`, read through `handtex.runtime.real_photos`; nothing of them is
written but the numbers). Writes bench/results/<output>.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from bench.machine import onnx_machine_info
from bench.paths import shown_path

RESULTS = Path(__file__).resolve().parent / "results"
# A seed that no training stage uses (warm-up 0 and 1_000_003, base 0, evaluate 2_000_003).
REALISM_SEED = 3_000_017
CALIBRATION_SEED = 3_000_019  # renders that measure the joint-definition offset, never scored
WELL_READ_PCK = 0.8  # a calibration hand counts when read this well (PCK@0.10, raw truth)
SHEET_TILES = 24
TILE = 160
log = logging.getLogger("bench.realism")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from training.synth.presets import ABLATION, VARIANTS

    parser.add_argument("--count", type=int, default=200, help="renders per configuration")
    parser.add_argument("--seed", type=int, default=REALISM_SEED, help="held-out engine seed")
    parser.add_argument(
        "--configs",
        default=",".join((*ABLATION, *VARIANTS)),
        help="comma-separated engine presets (training.synth.presets: the "
        "ablation steps, then variants such as +held_objects), one result "
        "row each",
    )
    parser.add_argument(
        "--real-root",
        type=Path,
        default=Path("../shared/realhands-dev"),
        help="annotated real photos (bench real's format); '' skips them",
    )
    parser.add_argument(
        "--frontend-dir",
        type=Path,
        default=Path("models/mediapipe"),
        help="folder with hand_landmark_full.onnx",
    )
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads")
    parser.add_argument("--output", default="realism", help="results file stem")
    parser.add_argument(
        "--calibration",
        type=int,
        default=200,
        help="renders (own seed, the last preset) that measure MediaPipe's joint "
        "definitions against our asset's; 0 skips the definition-matched PCK",
    )
    parser.add_argument(
        "--merge",
        action="store_true",
        help="keep the rows of configurations already in <output>.json that "
        "this run does not measure",
    )


# -- one hand ---------------------------------------------------------------------------------


def mirror_photo(image: np.ndarray, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A right hand's photo (H, W, 3) and keypoints (21, 2) -> the left hand's, mirrored
    about the vertical centre line (pixel edges: x -> W - x)."""
    from handtex.mirror import mirror_keypoints_2d

    return np.ascontiguousarray(image[:, ::-1]), mirror_keypoints_2d(keypoints, image.shape[1])


def keypoint_box(keypoints: np.ndarray) -> np.ndarray:
    """(4,) x1, y1, x2, y2 tight around (21, 2) keypoints: the box an annotator gives."""
    return np.concatenate([keypoints.min(0), keypoints.max(0)])


def read_hand(frontends: dict, image: np.ndarray, box: np.ndarray) -> dict:
    """Each front end's keypoints (21, 2), presence and right-hand score for one box."""
    out = {}
    for name, frontend in frontends.items():
        hand = frontend.landmarks_in_box(image, box)
        out[name] = {
            "keypoints": hand.keypoints,
            "presence": float(hand.presence),
            "right_score": float(hand.right_score),
        }
    return out


def summarise(reads: list[dict], hands: list[dict]) -> dict:
    """Figures of one set of hands: per front end PCK (bench.real's table), presence and
    handedness accuracy."""
    from bench.real import pck_table
    from handtex.frontend.landmarks import PRESENCE_THRESHOLD

    out = {}
    for name in reads[0]:
        presence = np.array([r[name]["presence"] for r in reads])
        right = np.array([r[name]["right_score"] >= 0.5 for r in reads])
        truth = np.array([h["side"] == "right" for h in hands])
        preds = [r[name]["keypoints"] for r in reads]
        moved = None
        if all(h.get("moved") is not None for h in hands):
            on_defs = [
                {**h, "keypoints": np.concatenate([h["moved"], h["keypoints"][:, 2:]], 1)}
                for h in hands
            ]
            moved = pck_table(preds, on_defs)["all"]
        out[name] = {
            **pck_table(preds, hands),
            "mediapipe_definitions": moved,
            "presence_median": round(float(np.median(presence)), 4),
            "presence_q10_q50_q90": np.round(np.quantile(presence, [0.1, 0.5, 0.9]), 4).tolist(),
            "presence_above_threshold": round(float((presence > PRESENCE_THRESHOLD).mean()), 4),
            "handedness_accuracy": round(float((right == truth).mean()), 4),
        }
    return out


# -- renders ----------------------------------------------------------------------------------


def render_hands(
    config_name: str,
    count: int,
    seed: int,
    frontends: dict,
    sheet: int,
    offsets: np.ndarray | None = None,
):
    """Render `count` held-out hands of a preset and read them.

    Returns (hands, reads, tiles, geometry): per hand the truth (bench.real's fields, plus
    `moved`: the truth on MediaPipe's joint definitions when `offsets` (21, 3) is given),
    the front ends' reads, up to `sheet` contact-sheet tiles, and per right-hand render its
    (21, 3) camera-frame keypoints, (3, 3) global rotation and (3, 3) intrinsics.
    """
    from scipy.spatial.transform import Rotation
    from tqdm import tqdm

    from training.synth.engine import SyntheticHands
    from training.synth.presets import preset

    engine = SyntheticHands(preset(config_name, count=count), seed)
    hands, reads, tiles, geometry = [], [], [], []
    for i in tqdm(range(count), desc=f"realism {config_name}"):
        full = engine.full_image(i)
        image, kp = full.image, full.keypoints_2d.astype(np.float64)
        rot = Rotation.from_rotvec(full.global_orient).as_matrix()
        k = full.intrinsics.astype(np.float64)
        kp3d = full.keypoints_3d.astype(np.float64)
        moved = None if offsets is None else moved_keypoints(kp3d, rot, k, offsets)
        side = "right"
        if i % 2:  # every other hand mirrored into a left one
            if moved is not None:
                _, moved = mirror_photo(image, moved)
            image, kp = mirror_photo(image, kp)
            side = "left"
        else:
            geometry.append((kp3d, rot, k))
        box = keypoint_box(kp)
        read = read_hand(frontends, image, box)
        hands.append(
            {
                "keypoints": np.concatenate([kp, np.ones((21, 1))], 1),
                "side": side,
                "norm": float(np.max(box[2:] - box[:2])),
                "source": side,
                "moved": moved,
            }
        )
        reads.append(read)
        if len(tiles) < sheet:
            tiles.append(sheet_tile(image, kp, read["default"], box))
    return hands, reads, tiles, geometry


# -- joint definitions ------------------------------------------------------------------------


def projection_jacobian(point: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(2, 3) d pixel / d camera-frame point for a pinhole K (3, 3) at `point` (3,)."""
    x, y, z = point
    fx, fy = k[0, 0], k[1, 1]
    return np.array([[fx / z, 0.0, -fx * x / z**2], [0.0, fy / z, -fy * y / z**2]])


def definition_offsets(geometry: list, reads: list[np.ndarray], norms: list[float]) -> np.ndarray:
    """(21, 3) metres, hand frame: where MediaPipe's keypoints sit against our asset's.

    Per keypoint, the offset o minimising sum over hands of |(read - truth) - J R o|^2 / norm^2
    (J: the projection's Jacobian at the true point, R: the hand's rotation, norm: the box's
    longer side, so every hand weighs the same), over hands the network reads well.
    """
    offsets = np.zeros((21, 3))
    for kpt in range(21):
        rows, rhs = [], []
        for (kp3d, rot, k), read, norm in zip(geometry, reads, norms, strict=True):
            kp2d = (kp3d @ k.T)[:, :2] / (kp3d @ k.T)[:, 2:]
            rows.append(projection_jacobian(kp3d[kpt], k) @ rot / norm)
            rhs.append((read[kpt] - kp2d[kpt]) / norm)
        offsets[kpt] = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)[0]
    return offsets


def moved_keypoints(
    kp3d: np.ndarray, rot: np.ndarray, k: np.ndarray, offsets: np.ndarray
) -> np.ndarray:
    """(21, 2) pixels of the camera-frame keypoints (21, 3) moved by hand-frame `offsets`."""
    p = (kp3d + offsets @ rot.T) @ k.T
    return p[:, :2] / p[:, 2:]


def calibrate(config_name: str, count: int, frontends: dict) -> dict:
    """MediaPipe's joint definitions, measured on `count` calibration renders (their own
    seed) of `config_name` that the default front end reads well."""
    hands, reads, _, geometry = render_hands(config_name, count, CALIBRATION_SEED, frontends, 0)
    right = [i for i, h in enumerate(hands) if h["side"] == "right"]
    good_geo, good_reads, good_norms = [], [], []
    for g, i in zip(geometry, right, strict=True):
        err = np.linalg.norm(
            reads[i]["default"]["keypoints"] - hands[i]["keypoints"][:, :2], axis=1
        )
        if (err / hands[i]["norm"] < 0.10).mean() >= WELL_READ_PCK:
            good_geo.append(g)
            good_reads.append(reads[i]["default"]["keypoints"])
            good_norms.append(hands[i]["norm"])
    if len(good_geo) < 5:
        raise SystemExit(f"only {len(good_geo)} well-read calibration renders: raise --calibration")
    offsets = definition_offsets(good_geo, good_reads, good_norms)
    mm = offsets * 1000.0
    return {
        "config": config_name,
        "seed": CALIBRATION_SEED,
        "renders": count,
        "well_read_hands": len(good_geo),
        "offsets_mm": np.round(mm, 1).tolist(),
        "offsets_norm_mm": np.round(np.linalg.norm(mm, axis=1), 1).tolist(),
    }


def sheet_tile(image: np.ndarray, truth: np.ndarray, read: dict, box: np.ndarray):
    """(TILE, TILE, 3) uint8: the hand's square surroundings (1.6x its box), truth white,
    the network coloured, its presence and side written under it."""
    from PIL import Image, ImageDraw

    from handtex.draw import draw_skeleton

    centre, side = (box[:2] + box[2:]) / 2, 1.6 * max(box[2:] - box[:2]) + 1.0
    x0, y0 = centre - side / 2
    crop = Image.fromarray(image).crop((x0, y0, x0 + side, y0 + side)).resize((TILE, TILE))
    scale = TILE / side
    to_tile = lambda p: (p - [x0, y0]) * scale  # noqa: E731
    draw_skeleton(
        crop, to_tile(truth), radius=2.0, colours=[(255, 255, 255)] * 21, bone=(160, 160, 160)
    )
    draw_skeleton(crop, to_tile(read["keypoints"]), radius=1.5)
    label = f"p {read['presence']:.2f} {'R' if read['right_score'] >= 0.5 else 'L'}"
    draw = ImageDraw.Draw(crop)
    draw.rectangle([0, TILE - 12, 6 * len(label) + 4, TILE], fill=(0, 0, 0))
    draw.text((2, TILE - 12), label, fill=(255, 255, 255))
    return np.asarray(crop)


def write_sheet(tiles: list[np.ndarray], path: Path, columns: int = 8) -> None:
    from PIL import Image

    rows = -(-len(tiles) // columns)
    sheet = np.full((rows * TILE, columns * TILE, 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * TILE : (r + 1) * TILE, c * TILE : (c + 1) * TILE] = t
    Image.fromarray(sheet).save(path, optimize=True)


# -- real photos ------------------------------------------------------------------------------


def real_hands(root: Path, frontends: dict) -> dict:
    """The same figures on the annotated real hands (`handtex.runtime.real_photos`)."""
    from tqdm import tqdm

    from handtex.runtime.real_photos import annotated, load_index, read_photo, source_of

    entries = annotated(load_index(root))
    hands, reads = [], []
    for e in tqdm(entries, desc="real photos"):
        box = np.asarray(e["bbox"], np.float64)
        reads.append(read_hand(frontends, read_photo(e["path"]), box))
        hands.append(
            {
                "keypoints": np.asarray(e["keypoints_2d"], np.float64),
                "norm": float(np.max(box[2:] - box[:2])),
                "source": source_of(e),
                "side": e.get("side"),
            }
        )
    out = summarise(reads, hands)
    known = [i for i, h in enumerate(hands) if h["side"] in ("left", "right")]
    for name in out:  # handedness only where the folder says the side
        right = [reads[i][name]["right_score"] >= 0.5 for i in known]
        truth = [hands[i]["side"] == "right" for i in known]
        out[name]["handedness_accuracy"] = (
            round(float(np.mean(np.equal(right, truth))), 4) if known else None
        )
        out[name]["handedness_known"] = len(known)
    return {"root": str(root), "hands": len(hands), **out}


# -- the run ----------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    import torch

    from handtex.frontend.pipeline import FrontEndSettings, HandFrontEnd
    from handtex.runtime.models import load_frontend

    torch.set_num_threads(1)  # the engine renders single-threaded anyway (determinism)
    models = load_frontend(args.frontend_dir, args.threads)
    one_pass = FrontEndSettings(box_rotations_deg=(0.0,), box_second_passes=0)
    frontends = {
        "default": HandFrontEnd(None, models.landmarks),
        "one_pass": HandFrontEnd(None, models.landmarks, one_pass),
    }
    offsets, calibration = None, None
    if args.calibration > 0:
        from training.synth.presets import ABLATION

        calibration = calibrate(ABLATION[-1], args.calibration, frontends)
        offsets = np.asarray(calibration["offsets_mm"]) / 1000.0
        log.info(
            "joint-definition offsets from %d well-read calibration hands: %s mm",
            calibration["well_read_hands"],
            calibration["offsets_norm_mm"],
        )
    out_json = RESULTS / f"{args.output}.json"
    previous = json.loads(out_json.read_text()) if args.merge and out_json.is_file() else {}
    rows = dict(previous.get("configs", {}))
    names = [n.strip() for n in args.configs.split(",") if n.strip()]
    for name in names:
        start = time.perf_counter()
        hands, reads, tiles, _ = render_hands(
            name, args.count, args.seed, frontends, SHEET_TILES, offsets
        )
        sheet = RESULTS / f"{args.output}_{name.replace('+', '')}.png"
        RESULTS.mkdir(exist_ok=True)
        write_sheet(tiles, sheet)
        rows[name] = {
            **summarise(reads, hands),
            "renders": args.count,
            "seconds": round(time.perf_counter() - start, 1),
            "sheet": shown_path(sheet),
        }
        d = rows[name]["default"]
        log.info(
            "%s: PCK@0.10 %.3f, presence median %.3f, handedness %.3f",
            name,
            d["all"]["pck@0.10"],
            d["presence_median"],
            d["handedness_accuracy"],
        )
    from training.synth.presets import ABLATION

    order = [n for n in ABLATION if n in rows] + [n for n in rows if n not in ABLATION]
    report = {
        "configs": {n: rows[n] for n in order},
        "seed": args.seed,
        "real": previous.get("real"),
        "definition_calibration": calibration or previous.get("definition_calibration"),
    }
    if str(args.real_root) not in ("", "."):
        if (args.real_root / "INDEX.json").is_file():
            report["real"] = real_hands(args.real_root, frontends)
        else:
            log.warning("%s has no INDEX.json: real-photo figures not measured", args.real_root)
    report["machine"] = onnx_machine_info()
    report["command"] = (
        f"python -m bench realism --count {args.count} --calibration "
        f"{args.calibration} --configs {','.join(names)}" + (" --merge" if args.merge else "")
    )
    out_json.write_text(json.dumps(report, indent=1))
    (RESULTS / f"{args.output}.md").write_text(markdown(report))
    log.info("wrote %s and %s", out_json, RESULTS / f"{args.output}.md")
    return 0


def markdown(report: dict) -> str:
    """The human-readable table: a row per engine configuration, the real photos last."""
    m = report["machine"]
    lines = [
        "# Render realism (generated by `python -m bench realism`)",
        "",
        f"Command: `{report['command']}` (engine seed {report['seed']}).",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, onnxruntime {m['onnxruntime']}, load "
        f"{m['loadavg_1_5_15']}.",
        "",
        "MediaPipe's landmark network given the true keypoint box. PCK: threshold x the "
        "box's longer side, all 21 keypoints; half the renders mirrored into left hands. "
        "*default*: the front end's crop search (4 rotations, upright second pass, "
        "mirrored trial); *one pass*: one upright crop.",
        "",
        "*on MP definitions*: PCK@0.10 against the true keypoints moved by MediaPipe's "
        "joint-definition offsets (measured on separate calibration renders, see below).",
        "",
        "| configuration | hands | PCK@0.05 | PCK@0.10 | PCK@0.15 | presence median "
        "(q10-q90) | presence > thr | handedness | one pass PCK@0.10 | one pass presence "
        "| PCK@0.10 on MP definitions |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def row(label: str, fig: dict, hands: int) -> str:
        d, o = fig["default"], fig["one_pass"]
        q = d["presence_q10_q50_q90"]
        hand = "" if d["handedness_accuracy"] is None else f"{d['handedness_accuracy']:.3f}"
        return (
            f"| {label} | {hands} | "
            + " | ".join(f"{d['all'][f'pck@{t}']:.3f}" for t in ("0.05", "0.10", "0.15"))
            + f" | {d['presence_median']:.3f} ({q[0]:.2f}-{q[2]:.2f}) | "
            f"{d['presence_above_threshold']:.3f} | {hand} | "
            f"{o['all']['pck@0.10']:.3f} | {o['presence_median']:.3f} | "
            + (
                f"{d['mediapipe_definitions']['pck@0.10']:.3f}"
                if d.get("mediapipe_definitions")
                else ""
            )
            + " |"
        )

    for name, fig in report["configs"].items():
        lines.append(row(f"renders: {name}", fig, fig["renders"]))
    from training.synth.presets import ABLATION

    variants = [n for n in report["configs"] if n not in ABLATION]
    if report.get("real"):
        lines.append(row("real photos (realhands-dev)", report["real"], report["real"]["hands"]))
    if variants:
        lines += [
            "",
            f"Rows {', '.join(variants)}: variants beside the default "
            f"(`{ABLATION[-1]}`), not ablation steps (training.synth.presets.VARIANTS).",
        ]
    cal = report.get("definition_calibration")
    if cal:
        lines += [
            "",
            f"Joint-definition offsets (MediaPipe minus our asset, hand frame, mm; "
            f"{cal['well_read_hands']} well-read hands of {cal['renders']} calibration "
            f"renders of `{cal['config']}`, seed {cal['seed']}): norms per keypoint "
            f"{cal['offsets_norm_mm']}.",
        ]
    lines += [
        "",
        "Contact sheets (true keypoints white, the network's coloured): "
        + ", ".join(f"`{f['sheet']}`" for f in report["configs"].values()),
        "",
    ]
    return "\n".join(lines)
