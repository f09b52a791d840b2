"""Real photos: the front end's keypoints, the detector's recall and the mesh's keypoints.

Reads a folder in the format of `../shared/realhands-dev` (`handtex.runtime.real_photos`:
`INDEX.json` and the photos it names). The photos are research-licensed: they are read
where they are and never copied; the pictures made from them go to bench/results/ and are
git-ignored.

On the annotated hands, PCK@0.05/0.10/0.15 (HaMeR's protocol, `handtex.pose_metrics.pck`:
threshold x the annotated box's longer side, keypoints with conf > 0.5, averaged per joint):
1. the landmark network given the annotated box, for several crop strategies (one pass,
   two passes re-cropped upright, the default search over crop rotations and the mirrored
   photo), with how many crops each runs and its time;
2. the detector path without boxes: recall (a detected hand whose keypoint box has
   IoU >= 0.3 with the annotated box), then PCK of the matched hands, and PCK counting a
   missed hand's keypoints as wrong; the same for the one hand `/reconstruct` keeps by
   default (hands=one);
3. the mesh's projected keypoints (`/reconstruct`'s `keypoints_2d`) with the box given and
   the side from the landmark network, beside the previous default (the regressor on the box
   alone, side right, no front end);
and per-stage p50 milliseconds of the service pipeline (texture and overlay included) with
and without the box. On the unlabelled photos: a contact sheet with every detected hand
drawn (rotated crop rect, keypoints, side and score) and one with the service's overlays.
Writes bench/results/<output>.{json,md} and bench/results/<output>_*.png (git-ignored).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path

import numpy as np

from bench.machine import onnx_machine_info
from bench.paths import shown_path

RESULTS = Path(__file__).resolve().parent / "results"
THRESHOLDS = (0.05, 0.10, 0.15)
MATCH_IOU = 0.3
log = logging.getLogger("bench.real")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--root",
        type=Path,
        default=Path("../shared/realhands-dev"),
        help="folder with INDEX.json and the photos",
    )
    parser.add_argument("--model-dir", type=Path, default=Path("models"))
    parser.add_argument(
        "--frontend-dir",
        type=Path,
        default=None,
        help="palm detector + landmark ONNX (default: models/mediapipe)",
    )
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime threads")
    parser.add_argument(
        "--repeat", type=int, default=3, help="timed repetitions per photo for the stage timings"
    )
    parser.add_argument("--tile", type=int, default=360, help="contact sheet tile height")
    parser.add_argument("--output", default="real", help="results file stem")


def frontend_variants():
    """The crop strategies compared on the annotated boxes (name -> FrontEndSettings)."""
    from handtex.frontend.pipeline import FrontEndSettings

    default = FrontEndSettings()
    return {
        "one pass": FrontEndSettings(box_rotations_deg=(0.0,), box_second_passes=0),
        "two passes (upright)": FrontEndSettings(
            box_rotations_deg=(0.0,), mirror_second_pass=False
        ),
        "4 rotations, two passes": FrontEndSettings(mirror_second_pass=False),
        "default": default,
        "4 rotations x mirror, two passes x mirror": FrontEndSettings(mirror_first_pass=True),
        "default at 1.6x": FrontEndSettings(box_scale=1.6),
    }


# -- scoring ----------------------------------------------------------------------------------


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two [x1, y1, x2, y2] boxes (handtex.frontend.nms's, for one pair)."""
    from handtex.frontend.nms import box_iou as ious

    return float(ious(np.asarray(a, np.float64), np.asarray(b, np.float64)[None])[0])


def pck_table(preds: list[np.ndarray | None], hands: list[dict]) -> dict:
    """PCK at THRESHOLDS over `hands` (None predictions score every keypoint wrong), overall
    and per source."""
    from handtex.pose_metrics import pck

    def score(idx: list[int]) -> dict[str, float]:
        gt = np.stack([hands[i]["keypoints"] for i in idx])
        pred = np.stack([preds[i] if preds[i] is not None else np.full((21, 2), 1e9) for i in idx])
        norm = np.array([hands[i]["norm"] for i in idx])
        out = pck(pred, gt[..., :2], gt[..., 2], norm, THRESHOLDS)
        return {f"pck@{t:.2f}": round(v, 4) for t, v in out.items()}

    table = {"all": score(list(range(len(hands)))), "hands": len(hands)}
    for src in sorted({h["source"] for h in hands}):
        table[src] = score([i for i, h in enumerate(hands) if h["source"] == src])
    return table


def mesh_reach(rec) -> float | None:
    """How far a hand's mesh is drawn past its keypoints' box, above or below, as a share of
    the box's longer side (what `handtex.runtime.pipeline.MESH_REACH` guesses before the
    fit, to start the overlay's PNG on the other rows); None when the mesh is not in the
    photo."""
    view = rec.view
    if view is None or view.frags is None or rec.hand is None:
        return None
    scale = view.scale[1]
    box = rec.hand.bbox
    side = scale * float((box[2:] - box[:2]).max())
    r0, r1 = view.rows
    return max(scale * float(box[1]) - r0, r1 - scale * float(box[3])) / side


def p50(values: list[float]) -> float:
    return round(float(np.median(values)), 2) if values else float("nan")


# -- the runs ---------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from tqdm import tqdm

    from handtex.frontend.pipeline import HandFrontEnd
    from handtex.runtime.errors import NoHandFound
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import MESH_REACH, Pipeline, StageTimer
    from handtex.runtime.real_photos import annotated, load_index, read_photo, source_of

    try:
        entries = load_index(args.root)
    except FileNotFoundError as err:
        raise SystemExit(str(err)) from err
    labelled = annotated(entries)
    unlabelled = [e for e in entries if e["keypoints_2d"] is None]
    models = load_models(args.model_dir, args.threads, args.frontend_dir)
    models.warm_up()
    pipeline = Pipeline(models)
    photos = {str(e["path"]): read_photo(e["path"]) for e in tqdm(entries, desc="read")}
    hands = [
        {
            "keypoints": np.asarray(e["keypoints_2d"], np.float64),
            "box": np.asarray(e["bbox"], np.float64),
            "source": source_of(e),
            "norm": float(np.max(np.subtract(e["bbox"][2:], e["bbox"][:2]))),
            "photo": photos[str(e["path"])],
            "image": e["image"],
        }
        for e in labelled
    ]
    report: dict = {
        "root": str(args.root),
        "annotated_hands": len(hands),
        "unlabelled_photos": len(unlabelled),
    }

    # 1. the landmark network given the boxes, per crop strategy
    variants, landmarks = {}, {}
    for name, settings in frontend_variants().items():
        counter = _CountingModel(models.frontend.landmarks)  # a counter costs nothing to time
        frontend = HandFrontEnd(models.frontend.palm, counter, settings)
        preds, ms = [], []
        for h in tqdm(hands, desc=f"landmarks {name}"):
            start = time.perf_counter()
            hand = frontend.landmarks_in_box(h["photo"], h["box"])
            ms.append(1000.0 * (time.perf_counter() - start))
            preds.append(hand.keypoints)
        landmarks[name] = preds
        variants[name] = {
            **pck_table(preds, hands),
            "crops_per_hand": round(counter.crops / len(hands), 2),
            "landmark_calls_per_hand": round(counter.calls / len(hands), 2),
            "ms_p50": p50(ms),
            "settings": dataclasses.asdict(settings),
        }
    report["landmarks_given_box"] = variants

    # 2. the detector without boxes
    detected, ious, det_ms = [], [], []
    for h in tqdm(hands, desc="detector"):
        start = time.perf_counter()
        found = pipeline.find_hands(h["photo"], hands="all")
        det_ms.append(1000.0 * (time.perf_counter() - start))
        best = max(found, key=lambda f: box_iou(f.bbox, h["box"]), default=None)
        iou = box_iou(best.bbox, h["box"]) if best is not None else 0.0
        ious.append(round(iou, 3))
        detected.append(best.keypoints if best is not None and iou >= MATCH_IOU else None)
    matched = [i for i, d in enumerate(detected) if d is not None]
    # The service's default without a box: the one most present hand (hands=one), whose
    # second landmark pass goes to the best first pass (`HandFrontEnd.hands_from_palms`); the
    # same without the second pass's mirrored crop, and without the first pass (what each
    # buys), each to its fitted mesh.
    one_hand = {}
    for name, settings in (
        ("default", pipeline.frontend.settings),
        (
            "no mirrored second pass",
            dataclasses.replace(pipeline.frontend.settings, mirror_second_pass=False),
        ),
        ("no first pass", dataclasses.replace(pipeline.frontend.settings, rect_first_pass=False)),
    ):
        variant = pipeline if name == "default" else Pipeline(models, frontend=settings)
        found, fitted, ms = [], [], []
        for h in tqdm(hands, desc=f"detector, one hand, {name}"):
            timer = StageTimer()
            try:
                rec = variant.reconstruct_hands(
                    h["photo"], "auto", None, "one", texture=False, overlay=False, timer=timer
                ).hands[0]
            except NoHandFound:
                rec = None
            stages = timer.total()
            ms.append(
                sum(stages.get(k, 0.0) for k in ("palm_detector", "landmark_network", "frontend"))
            )
            ok = rec is not None and box_iou(rec.bbox, h["box"]) >= MATCH_IOU
            found.append(rec.hand.keypoints if ok else None)
            fitted.append(rec.keypoints_2d if ok else None)
        one_hand[name] = {
            "found": sum(d is not None for d in found),
            "pck_missed_as_wrong": pck_table(found, hands),
            "mesh_pck_missed_as_wrong": pck_table(fitted, hands),
            "ms_p50": p50(ms),
        }
    report["detector"] = {
        "recall@iou0.3": round(len(matched) / len(hands), 4),
        "ious": ious,
        "pck_matched": pck_table([detected[i] for i in matched], [hands[i] for i in matched])
        if matched
        else None,
        "pck_missed_as_wrong": pck_table(detected, hands),
        "ms_p50": p50(det_ms),
        "one_hand": one_hand,
    }

    # 3. the mesh's keypoints: fitted (the default, started from the keypoint regressor),
    # fitted from the landmarks alone, each start before its fit, the image regressor alone,
    # and the previous default
    from handtex.camera import intrinsics
    from handtex.fit import hand_keypoints_2d

    mesh = {
        name: []
        for name in (
            "fitted",
            "fitted_from_landmarks",
            "keypoint_regressor",
            "landmark_init",
            "image_regressor",
            "previous_default",
            "fitted_detector",
        )
    }
    residuals, fit_ms, reach = [], [], []
    regressor_only = Pipeline(models, mesh="regressor")
    landmarks_only = Pipeline(dataclasses.replace(models, keypoint_session=None))
    for h in tqdm(hands, desc="mesh"):
        res = pipeline.reconstruct_hands(
            h["photo"], "auto", h["box"], "one", texture=False, overlay=False
        )
        rec = res.hands[0]
        mesh["fitted"].append(rec.keypoints_2d)
        residuals.append((rec.fit.residual_box_before, rec.fit.residual_box_after))
        fit_ms.append(rec.fit.ms)
        k = intrinsics(rec.focal_length[0], rec.principal_point)
        w, h_ = rec.image_size
        if models.keypoint_session is not None:
            init = pipeline.keypoint_init(rec.hand, rec.side, (w, h_), rec.focal_length[0])
            mesh["keypoint_regressor"].append(hand_keypoints_2d(models.asset, init, k, rec.side))
        init = pipeline.fitter.init_from_landmarks(
            rec.hand.world_landmarks, rec.hand.keypoints, k, side=rec.side
        )
        mesh["landmark_init"].append(hand_keypoints_2d(models.asset, init, k, rec.side))
        alt = landmarks_only.reconstruct_hands(
            h["photo"], "auto", h["box"], "one", texture=False, overlay=False
        )
        mesh["fitted_from_landmarks"].append(alt.hands[0].keypoints_2d)
        reg = regressor_only.reconstruct_hands(
            h["photo"], "auto", h["box"], "one", texture=False, overlay=False
        )
        mesh["image_regressor"].append(reg.hands[0].keypoints_2d)
        old = pipeline.regress_hand(h["photo"], "right", h["box"])
        mesh["previous_default"].append(old.keypoints_2d)
        res = pipeline.reconstruct_hands(h["photo"], "auto", None, "all", texture=False)
        reach += [mesh_reach(r) for r in res.hands]
        best = max(res.hands, key=lambda r: box_iou(r.bbox, h["box"]), default=None)
        ok = best is not None and box_iou(best.bbox, h["box"]) >= MATCH_IOU
        mesh["fitted_detector"].append(best.keypoints_2d if ok else None)
    residuals = np.array(residuals)
    report["mesh_keypoints"] = {
        **{name: pck_table(v, hands) for name, v in mesh.items() if v},
        "fit_residual_box_median_before_after": np.round(np.median(residuals, 0), 4).tolist(),
        "fit_ms_p50": p50(fit_ms),
        "keypoint_regressor_file": models.keypoint_file.path.name if models.keypoint_file else None,
    }

    # 4. per-stage timings of the service pipeline (texture and overlay included)
    report["timings_ms_p50"] = {}
    for label, with_box in (("with_box", True), ("without_box", False)):
        stages: dict[str, list[float]] = {}
        for h in tqdm(hands, desc=f"timing {label}"):
            for _ in range(args.repeat):
                timer = StageTimer()
                try:
                    pipeline.reconstruct_hands(
                        h["photo"], "auto", h["box"] if with_box else None, "one", timer=timer
                    )
                except NoHandFound:
                    continue
                for k, v in timer.total().items():
                    stages.setdefault(k, []).append(v)
        report["timings_ms_p50"][label] = {k: p50(v) for k, v in stages.items()}

    # 5. pictures of the unlabelled photos (and the annotated ones), git-ignored
    sheets = write_sheets(
        pipeline, unlabelled, photos, hands, landmarks["default"], mesh["fitted"], args
    )
    reach = [r for r in reach + sheets.pop("mesh_reach") if r is not None]
    report["mesh_reach"] = {
        "hands": len(reach),
        "guess": MESH_REACH,
        **{
            name: round(float(np.quantile(reach, q)), 3) if reach else None
            for name, q in (("median", 0.5), ("p90", 0.9), ("max", 1.0))
        },
    }
    report["pictures"] = sheets
    report["machine"] = onnx_machine_info()
    report["command"] = f"python -m bench real --root {args.root}" + (
        f" --threads {args.threads}" if args.threads else ""
    )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(json.dumps(report, indent=1, default=float))
    (RESULTS / f"{args.output}.md").write_text(markdown(report))
    log.info("wrote %s and %s", RESULTS / f"{args.output}.json", RESULTS / f"{args.output}.md")
    return 0


class _CountingModel:
    """A landmark model wrapper that counts calls and crops (to report each strategy's cost)."""

    def __init__(self, model):
        self.model, self.calls, self.crops = model, 0, 0

    def __call__(self, images):
        self.calls += 1
        self.crops += len(images)
        return self.model(images)


# -- pictures ---------------------------------------------------------------------------------


def _fit_height(image: np.ndarray, height: int) -> np.ndarray:
    from PIL import Image

    h, w = image.shape[:2]
    return np.asarray(Image.fromarray(image).resize((max(1, round(w * height / h)), height)))


def _rows(tiles: list[np.ndarray], width: int = 1800) -> np.ndarray:
    """Tiles of equal height packed left to right into rows of at most `width` pixels (or
    the widest tile)."""
    width = max(width, max(t.shape[1] for t in tiles))
    rows, row, used = [], [], 0
    for t in tiles:
        if row and used + t.shape[1] > width:
            rows.append(row)
            row, used = [], 0
        row.append(t)
        used += t.shape[1]
    if row:
        rows.append(row)
    height = tiles[0].shape[0]
    out = np.full((height * len(rows), width, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        x = 0
        for t in row:
            w = min(t.shape[1], width - x)
            out[r * height : (r + 1) * height, x : x + w] = t[:, :w]
            x += w
    return out


def write_sheets(pipeline, unlabelled, photos, hands, hand_landmarks, meshes, args) -> dict:
    """Detected hands on the unlabelled photos, the service's overlays on them, and the
    annotated hands (truth white, landmark network coloured); returns what was found."""
    from PIL import Image

    from handtex.draw import draw_box, draw_polygon, draw_skeleton

    found_tiles, overlay_tiles, found, reach = [], [], {}, []
    for e in unlabelled:
        photo = photos[str(e["path"])]
        res = pipeline.reconstruct_hands(photo, "auto", None, "all")
        reach += [mesh_reach(r) for r in res.hands]
        img = Image.fromarray(photo.copy())
        width = max(2, round(max(photo.shape[:2]) / 400))
        for rec in res.hands:
            hand = rec.hand
            draw_polygon(img, hand.rect.corners(), (255, 220, 0), width)
            draw_skeleton(img, hand.keypoints, radius=1.5 * width, width=width)
            draw_box(
                img,
                rec.bbox,
                (0, 200, 255),
                f"{rec.side} p{hand.presence:.2f} d{hand.detection_score:.2f}",
                width,
            )
        found[e["image"]] = [
            {
                "side": r.side,
                "presence": round(float(r.hand.presence), 3),
                "detection_score": round(float(r.hand.detection_score), 3),
                "bbox": np.round(r.bbox, 1).tolist(),
            }
            for r in res.hands
        ]
        found_tiles.append(_fit_height(np.asarray(img), args.tile))
        if res.overlay is not None:
            # photo | overlay | each hand's texture (the photo's texels kept, the rest completed)
            parts = [_fit_height(photo, args.tile), _fit_height(res.overlay, args.tile)]
            parts += [
                _fit_height((np.clip(r.texture, 0, 1) * 255).astype(np.uint8), args.tile)
                for r in res.hands
                if r.texture is not None
            ]
            overlay_tiles.append(np.concatenate(parts, 1))
    ann_tiles = []
    for h, keypoints, mesh in zip(hands, hand_landmarks, meshes, strict=True):
        img = Image.fromarray(h["photo"].copy())
        width = max(1, round(max(h["photo"].shape[:2]) / 400))
        truth = np.where(h["keypoints"][:, 2:] > 0.5, h["keypoints"][:, :2], np.nan)
        draw_skeleton(
            img,
            truth,
            radius=1.5 * width,
            width=width,
            colours=[(255, 255, 255)] * 21,
            bone=(128, 128, 128),
        )
        draw_skeleton(img, keypoints, radius=1.5 * width, width=width)
        draw_skeleton(
            img, mesh, radius=width, width=width, colours=[(0, 0, 0)] * 21, bone=(0, 0, 0)
        )
        draw_box(img, h["box"], (255, 255, 255), None, width)
        ann_tiles.append(_fit_height(np.asarray(img), args.tile // 2))
    out = {}
    for name, tiles in (
        ("detected", found_tiles),
        ("overlays", overlay_tiles),
        ("annotated", ann_tiles),
    ):
        if tiles:
            path = RESULTS / f"{args.output}_{name}.png"
            RESULTS.mkdir(exist_ok=True)
            Image.fromarray(_rows(tiles)).save(path)
            out[name] = shown_path(path)
    out["found_on_unlabelled"] = found
    out["mesh_reach"] = reach
    return out


def markdown(report: dict) -> str:
    """The human-readable summary."""
    lines = [
        "# Real photos (generated by `python -m bench real`)",
        "",
        f"Command: `{report['command']}`",
        "",
        f"Machine: {report['machine']['cpu']}, {report['machine']['cores']} cores, "
        f"onnxruntime {report['machine']['onnxruntime']}, load "
        f"{report['machine']['loadavg_1_5_15']}.",
        "",
        f"{report['annotated_hands']} annotated hands, "
        f"{report['unlabelled_photos']} unlabelled photos. PCK: HaMeR's protocol "
        "(threshold x the annotated box's longer side).",
        "",
    ]
    sources = sorted(
        k
        for k in report["landmarks_given_box"]["default"]
        if k.startswith("mmpose") or k.endswith("images")
    )

    def row(label: str, table: dict, extra: str = "") -> str:
        cells = [f"{table['all'][f'pck@{t:.2f}']:.3f}" for t in THRESHOLDS]
        cells += [f"{table[s]['pck@0.10']:.3f}" if s in table else "" for s in sources]
        return f"| {label} | " + " | ".join(cells) + f" | {extra} |"

    head = (
        "| keypoints | PCK@0.05 | PCK@0.10 | PCK@0.15 | "
        + " | ".join(f"{s} @0.10" for s in sources)
        + " | cost |"
    )
    lines += [head, "|" + "---|" * (5 + len(sources))]
    for name, v in report["landmarks_given_box"].items():
        lines.append(
            row(
                f"landmarks, box given, {name}",
                v,
                f"{v['crops_per_hand']} crops in {v['landmark_calls_per_hand']} "
                f"calls, {v['ms_p50']} ms",
            )
        )
    det = report["detector"]
    if det["pck_matched"]:
        lines.append(
            row("landmarks, detector (matched hands)", det["pck_matched"], f"{det['ms_p50']} ms")
        )
    lines.append(row("landmarks, detector (missed = wrong)", det["pck_missed_as_wrong"]))
    for name, one in det.get("one_hand", {}).items():
        lines.append(
            row(
                f"landmarks, detector, the one hand /reconstruct keeps, {name} (missed = wrong)",
                one["pck_missed_as_wrong"],
                f"{one['found']}/{report['annotated_hands']} the annotated hand, "
                f"{one['ms_p50']} ms (front end, both networks)",
            )
        )
        if "mesh_pck_missed_as_wrong" in one:
            lines.append(
                row(
                    f"mesh fitted, detector, the one hand /reconstruct keeps, {name} "
                    "(missed = wrong)",
                    one["mesh_pck_missed_as_wrong"],
                )
            )
    mesh = report["mesh_keypoints"]
    before, after = mesh["fit_residual_box_median_before_after"]
    labels = {
        "fitted": (
            "mesh fitted (default: from the keypoint regressor), box, side auto",
            f"fit {mesh['fit_ms_p50']} ms; residual {before:.3f} -> {after:.3f} of the box",
        ),
        "keypoint_regressor": ("mesh of the keypoint regressor alone (the fit's start)", ""),
        "fitted_from_landmarks": ("mesh fitted from the landmarks alone (no regressor)", ""),
        "landmark_init": ("mesh of the landmark initialisation alone (Kabsch + IK)", ""),
        "fitted_detector": ("mesh fitted, detector, side auto (missed = wrong)", ""),
        "image_regressor": ("mesh of regressor.onnx alone (HANDTEX_MESH=regressor)", ""),
        "previous_default": ("mesh, previous default (box, side right, regressor.onnx)", ""),
    }
    for name, (label, extra) in labels.items():
        if name in mesh:
            lines.append(row(label, mesh[name], extra))
    lines += [
        "",
        f"Detector recall at IoU >= {MATCH_IOU}: {det['recall@iou0.3']:.3f} (IoUs: {det['ious']}).",
        "",
        "Service pipeline p50 ms per stage (texture and overlay included, no HTTP):",
        "",
    ]
    for label, stages in report["timings_ms_p50"].items():
        lines.append(f"- {label}: " + ", ".join(f"{k} {v}" for k, v in stages.items()))
    reach = report.get("mesh_reach")
    if reach and reach["hands"]:
        lines += [
            "",
            f"How far the fitted meshes are drawn past their keypoints' boxes, above "
            f"or below, as a share of the box's longer side ({reach['hands']} hands "
            f"found by the detector on all the photos): median {reach['median']}, "
            f"9 in 10 within {reach['p90']}, at most {reach['max']} (the service "
            f"starts the overlay's PNG on the rows beyond MESH_REACH = "
            f"{reach['guess']} of it before the fit).",
        ]
    lines += ["", "Hands found on the unlabelled photos:", ""]
    for image, found in report["pictures"]["found_on_unlabelled"].items():
        desc = (
            "; ".join(
                f"{f['side']} (presence {f['presence']}, detector {f['detection_score']})"
                for f in found
            )
            or "none"
        )
        lines.append(f"- {image}: {len(found)}: {desc}")
    pics = {k: v for k, v in report["pictures"].items() if k != "found_on_unlabelled"}
    lines += [
        "",
        "Pictures (git-ignored: the photos are research-licensed): "
        + ", ".join(f"`{v}`" for v in pics.values()),
        "",
    ]
    return "\n".join(lines)
