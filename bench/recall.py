"""Detector recall: hands found without a box, false hands, and what the tile passes cost.

Front-end variants (`variants()`: the whole photo only, the default "auto" tiling, every
tile pass, more hands, MediaPipe's IoU-only palm NMS) each run `HandFrontEnd.detect_hands`
on three sets:
1. the annotated hands of a folder in the format of `../shared/realhands-dev`: recall, a
   hand counting as found when a detected hand's keypoint box has IoU >= 0.3 with its box
   (`bench real`'s rule), overall and for hands whose box side is >= 40 px;
2. its unlabelled photos: hands found against the hands visible, counted by eye
   (`bench/data/visible_hands.json`: a rough centre per visible hand); a found hand is
   correct when its keypoint box holds a visible hand's centre that no more present found
   hand took, else it is false (a duplicate or not a hand);
3. hand-free photos (`--hand-free`, default: the sample images shipped in the scikit-image,
   matplotlib and scikit-learn wheels when those packages are importable, read where they
   are; their licences are listed with them in the results): every hand found there is
   false.
Cost, on the same photos in the same run: each variant's detect_hands ms, detector calls
and landmark crops; each detector pass's own ms (its detector call with its NMS, and the
landmark passes on its new palms), for photos where it finds a hand and where it does not;
and /reconstruct's (the core pipeline's, texture and overlay included) ms with and without
a box, tiles off against the default. Photos are research-licensed: read where they are;
the contact sheet goes to bench/results/<output>_detected.png (git-ignored).
Writes bench/results/<output>.{json,md}.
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
VISIBLE = Path(__file__).resolve().parent / "data" / "visible_hands.json"
MATCH_IOU = 0.3
MIN_SIDE = 40.0  # px: the "hands >= 40 px"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
# Shipped sample images with a hand in them (kept out of the hand-free set): skimage's
# astronaut (a gloved hand on the helmet) and cameraman (a hand on the camera).
NOT_HAND_FREE = ("astronaut.png", "camera.png")
# Licences of the shipped samples, as their packages state them (skimage/data/_fetchers.py
# docstrings; matplotlib's sample_data); others: "see the package".
SAMPLE_LICENCES = {
    "brick.png": "CC0 (cc0textures.com)",
    "grass.png": "CC0 (cc0textures.com)",
    "gravel.png": "CC0 (cc0textures.com)",
    "cell.png": "CC0",
    "chelsea.png": "CC0 (Stefan van der Walt)",
    "coffee.png": "CC0 (Rachel Michetti)",
    "coins.png": "no known copyright restrictions",
    "horse.png": "CC0 (Andreas Preuss)",
    "hubble_deep_field.jpg": "public domain (NASA)",
    "ihc.png": "no known copyright restrictions",
    "microaneurysms.png": "CC0 (Andreas Maier)",
    "retina.jpg": "CC0 1.0",
    "rocket.jpg": "public domain (SpaceX)",
    "text.png": "public domain",
    "grace_hopper.jpg": "public domain (US Navy photo)",
    "china.jpg": "CC BY 2.0 (danielbuechele, sklearn's README.txt)",
    "flower.jpg": "CC BY 2.0 (vultilion, sklearn's README.txt)",
}
log = logging.getLogger("bench.recall")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--root",
        type=Path,
        default=Path("../shared/realhands-dev"),
        help="folder with INDEX.json and the photos",
    )
    parser.add_argument(
        "--hand-free",
        type=Path,
        action="append",
        default=None,
        help="folder of photos without hands (repeatable; default: the sample images of "
        "installed scikit-image, matplotlib and scikit-learn)",
    )
    parser.add_argument("--frontend-dir", type=Path, default=Path("models/mediapipe"))
    parser.add_argument("--model-dir", type=Path, default=Path("models"))
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime threads")
    parser.add_argument(
        "--repeat", type=int, default=1, help="timed repetitions of /reconstruct per photo"
    )
    parser.add_argument("--tile", type=int, default=360, help="contact sheet tile height")
    parser.add_argument("--output", default="recall", help="results file stem")
    parser.add_argument(
        "--variants",
        nargs="+",
        default=None,
        help="run only these front-end variants (names of `variants()`; default all)",
    )


def variants() -> dict:
    """The front-end settings compared (name -> FrontEndSettings); "default" is the shipped."""
    from handtex.frontend.pipeline import FrontEndSettings

    return {
        # main before issue 24 but for its duplicate rule (keypoint-box IoU, here the share
        # of the less present box inside the other: the figures of main's own code are in
        # the results' notes)
        "before: whole photo, 4 hands, IoU-only rules": FrontEndSettings(
            tiling="never",
            max_hands=4,
            same_palm_distance=None,
            duplicate_distance=None,
            partial_area=0.0,
        ),
        "whole photo only": FrontEndSettings(tiling="never"),
        "default": FrontEndSettings(),
        "every tile pass": FrontEndSettings(tiling="always"),
        "default, tile presence 0.5": FrontEndSettings(tile_presence_threshold=0.5),
        "default, max_hands 4": FrontEndSettings(max_hands=4),
        "default, IoU-only palm NMS": FrontEndSettings(same_palm_distance=None),
        # Hand regions from the body (handtex.frontend.pose): the default's palm passes, then
        # the pose pass ("auto": while fewer hands than wanted; "always": on every photo).
        "default + pose": FrontEndSettings(pose="auto"),
        "default + pose, wrist visibility 0.1": FrontEndSettings(
            pose="auto", pose_hand_visibility=0.1
        ),
        "whole photo + pose": FrontEndSettings(tiling="never", pose="auto"),
    }


# The variants that get the pose networks (the others run without them, as before).
POSE_VARIANT_NAMES = (
    "default + pose",
    "default + pose, wrist visibility 0.1",
    "whole photo + pose",
)


# -- photo sets -------------------------------------------------------------------------------


def default_hand_free() -> list[Path]:
    """The sample-image folders of scikit-image and matplotlib, where installed."""
    import importlib.util

    folders = []
    for package, sub in (
        ("skimage", "data"),
        ("matplotlib", "mpl-data/sample_data"),
        ("sklearn", "datasets/images"),
    ):
        spec = importlib.util.find_spec(package)
        if spec is not None and spec.submodule_search_locations:
            folder = Path(next(iter(spec.submodule_search_locations))) / sub
            if folder.is_dir():
                folders.append(folder)
    return folders


def hand_free_photos(folders: list[Path]) -> dict[str, np.ndarray]:
    """name -> (H, W, 3) uint8 RGB for the colour or grey photos of `folders` (tiny icons,
    under 64 px, and the images known to show a hand are left out)."""
    from handtex.runtime.real_photos import read_photo

    photos = {}
    for folder in folders:
        for path in sorted(folder.iterdir()):
            if path.suffix.lower() not in IMAGE_SUFFIXES or path.name in NOT_HAND_FREE:
                continue
            photo = read_photo(path)
            if min(photo.shape[:2]) >= 64:
                photos[f"{folder.parent.name}/{folder.name}/{path.name}"] = photo
    return photos


# -- scoring ----------------------------------------------------------------------------------


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    from handtex.frontend.nms import box_iou as ious

    return float(ious(np.asarray(a, np.float64), np.asarray(b, np.float64)[None])[0])


def recall(found: list[list], boxes: list[np.ndarray]) -> dict:
    """Recall at IoU >= MATCH_IOU of each annotated box (one photo each) by the found hands."""
    ious = [
        max((box_iou(h.bbox, box) for h in hands), default=0.0)
        for hands, box in zip(found, boxes, strict=True)
    ]
    hit = [iou >= MATCH_IOU for iou in ious]
    large = [i for i, b in enumerate(boxes) if float(np.max(b[2:] - b[:2])) >= MIN_SIDE]
    return {
        "recall": round(float(np.mean(hit)), 4),
        f"recall_side>={MIN_SIDE:.0f}px": round(float(np.mean([hit[i] for i in large])), 4),
        "hands": len(boxes),
        f"hands_side>={MIN_SIDE:.0f}px": len(large),
        "ious": [round(x, 3) for x in ious],
    }


def match_visible(hands: list, centres: list[list[float]]) -> tuple[int, int]:
    """(correct, false) found hands: most present first, a hand is correct when its keypoint
    box holds a visible centre not taken yet; of several, it takes the one inside the fewest
    other found hands' boxes, then the nearest to its box centre (so that a large box does
    not take a neighbour's hand). Two detections of one hand over two overlapping visible
    hands can still both count: the centres are rough, not boxes."""

    def holds(box, c):
        return bool(np.all(c >= box[:2]) and np.all(c <= box[2:]))

    free = [np.asarray(c, np.float64) for c in centres]
    order = sorted(hands, key=lambda h: -h.presence)
    correct = 0
    for k, hand in enumerate(order):
        box = hand.bbox
        inside = [i for i, c in enumerate(free) if holds(box, c)]
        if inside:
            mid = (box[:2] + box[2:]) / 2.0
            others = [h.bbox for h in order[k + 1 :]]

            def cost(i, mid=mid, others=others):
                shared = sum(holds(b, free[i]) for b in others)
                return shared, float(np.linalg.norm(free[i] - mid))

            free.pop(min(inside, key=cost))
            correct += 1
    return correct, len(hands) - correct


class _Counting:
    """A network callable that counts its calls and the images it was given."""

    def __init__(self, model):
        self.model, self.calls, self.images = model, 0, 0

    def __call__(self, images):
        self.calls += 1
        self.images += len(images)
        return self.model(images)


def p50(values: list[float]) -> float | None:
    return round(float(np.median(values)), 2) if values else None


# -- the runs ---------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from tqdm import tqdm

    from handtex.frontend.pipeline import HandFrontEnd
    from handtex.frontend.pose import PoseModels
    from handtex.runtime.models import load_frontend, load_pose_models
    from handtex.runtime.real_photos import annotated, load_index, read_photo

    try:
        entries = load_index(args.root)
    except FileNotFoundError as err:
        raise SystemExit(str(err)) from err
    frontend = load_frontend(args.frontend_dir, args.threads)
    frontend.warm_up()
    labelled = annotated(entries)
    visible = json.loads(VISIBLE.read_text())["photos"]
    unlabelled = [e for e in entries if e["keypoints_2d"] is None]
    photos = {e["image"]: read_photo(e["path"]) for e in tqdm(entries, desc="read")}
    folders = args.hand_free if args.hand_free is not None else default_hand_free()
    free = hand_free_photos(folders)
    log.info("%d hand-free photos from %s", len(free), [str(f) for f in folders])

    report: dict = {
        "root": str(args.root),
        "annotated_hands": len(labelled),
        "unlabelled_photos": len(unlabelled),
        "hand_free_folders": [str(f) for f in folders],
        "hand_free_photos": {
            k: SAMPLE_LICENCES.get(k.rsplit("/", 1)[-1], "see the package") for k in sorted(free)
        },
        "variants": {},
    }
    found_default = {}
    pose_models = load_pose_models(args.frontend_dir, args.threads)
    chosen = {k: v for k, v in variants().items() if args.variants is None or k in args.variants}
    for name, settings in chosen.items():
        palm, landmarks = _Counting(frontend.palm), _Counting(frontend.landmarks)
        pose = None
        if name in POSE_VARIANT_NAMES and pose_models is not None:
            pose = PoseModels(*(_Counting(m) for m in vars(pose_models).values()))
        front = HandFrontEnd(palm, landmarks, settings, pose)
        ms: dict[str, list[float]] = {"annotated": [], "unlabelled": [], "hand_free": []}

        def detect(photo, kind, front=front, ms=ms):
            start = time.perf_counter()
            hands = front.detect_hands(photo)
            ms[kind].append(1000.0 * (time.perf_counter() - start))
            return hands

        found = [detect(photos[e["image"]], "annotated") for e in tqdm(labelled, desc=name)]
        boxes = [np.asarray(e["bbox"], np.float64) for e in labelled]
        per_photo = {}
        for e in unlabelled:
            hands = detect(photos[e["image"]], "unlabelled")
            correct, false = match_visible(hands, visible.get(e["image"], []))
            per_photo[e["image"]] = {
                "visible": len(visible.get(e["image"], [])),
                "found": len(hands),
                "correct": correct,
                "false": false,
                "passes": sorted({h.detector_pass for h in hands}),
            }
            if name == "default":
                found_default[e["image"]] = hands
        on_free = {k: len(detect(photo, "hand_free")) for k, photo in free.items()}
        photos_run = len(labelled) + len(unlabelled) + len(free)
        report["variants"][name] = {
            "settings": dataclasses.asdict(settings),
            "annotated": recall(found, boxes),
            "unlabelled": {
                "visible": sum(v["visible"] for v in per_photo.values()),
                "found": sum(v["found"] for v in per_photo.values()),
                "correct": sum(v["correct"] for v in per_photo.values()),
                "false": sum(v["false"] for v in per_photo.values()),
                "per_photo": per_photo,
            },
            "hand_free": {
                "photos": len(free),
                "hands_found": sum(on_free.values()),
                "photos_with_a_hand": sum(n > 0 for n in on_free.values()),
                "per_photo": {k: n for k, n in on_free.items() if n},
            },
            "cost": {
                "detect_hands_ms_p50": {k: p50(v) for k, v in ms.items()},
                "detect_hands_ms_mean_all": round(float(np.mean(sum(ms.values(), []))), 2),
                "detector_calls_per_photo": round(palm.calls / photos_run, 2),
                "detector_images_per_photo": round(palm.images / photos_run, 2),
                "landmark_crops_per_photo": round(landmarks.images / photos_run, 2),
                "pose_detector_calls_per_photo": round(pose.detector.calls / photos_run, 2)
                if pose
                else 0.0,
                "pose_landmark_crops_per_photo": round(pose.landmarks.images / photos_run, 2)
                if pose
                else 0.0,
                "recrop_crops_per_photo": round(pose.recrop.images / photos_run, 2)
                if pose
                else 0.0,
            },
        }
    everything = {**{e["image"]: photos[e["image"]] for e in entries}, **free}
    report["passes"] = pass_costs(frontend, everything)
    if pose_models is not None:
        report["passes"]["pose"] = pose_pass_costs(frontend, pose_models, everything)
    report["reconstruct_ms"] = reconstruct_costs(args, labelled, unlabelled, photos)
    report["pictures"] = write_sheet(unlabelled, photos, found_default, visible, args)
    report["machine"] = onnx_machine_info()
    report["command"] = f"python -m bench recall --root {args.root}" + "".join(
        f" --hand-free {f}" for f in args.hand_free or []
    )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.output}.json").write_text(json.dumps(report, indent=1, default=float))
    (RESULTS / f"{args.output}.md").write_text(markdown(report))
    log.info("wrote %s and %s", RESULTS / f"{args.output}.json", RESULTS / f"{args.output}.md")
    return 0


def pass_costs(frontend, photos: dict[str, np.ndarray]) -> dict:
    """Each detector pass on its own, every pass run on every photo (tiling "always", the
    tile sizes "auto" allows): ms of its detector call + NMS, and of the landmark passes on
    the palms no earlier pass saw; split by whether the pass found a hand."""
    from handtex.frontend.nms import same_palm
    from handtex.frontend.palm import PalmDetections
    from handtex.frontend.pipeline import FrontEndSettings, HandFrontEnd

    auto = HandFrontEnd(frontend.palm, frontend.landmarks)
    front = HandFrontEnd(frontend.palm, frontend.landmarks, FrontEndSettings(tiling="always"))
    s = front.settings
    out: dict[str, dict[str, list[float]]] = {}
    for photo in photos.values():
        seen = None
        allowed = {p.name for p in auto.detector_passes(photo.shape[1], photo.shape[0])}
        for i, detector_pass in enumerate(front.detector_passes(photo.shape[1], photo.shape[0])):
            if detector_pass.name not in allowed:
                continue
            start = time.perf_counter()
            palms = front.detect_palms(photo, detector_pass)
            mid = time.perf_counter()
            if seen is not None and len(seen) and len(palms):
                new = [
                    not same_palm(palms.take([j]), seen, s.nms_iou, s.same_palm_distance).any()
                    for j in range(len(palms))
                ]
                palms = palms.take(np.flatnonzero(new))
            palms = palms.take(np.arange(min(len(palms), s.max_hands)))
            seen = palms if seen is None else PalmDetections.concatenate([seen, palms])
            threshold = s.presence_threshold if i == 0 else s.tile_presence_threshold
            hands = front.hands_from_palms(photo, palms, None, detector_pass.name, threshold)
            end = time.perf_counter()
            row = out.setdefault(detector_pass.name, {})
            key = "with_a_hand" if hands else "without_a_hand"
            row.setdefault(f"detector_ms_{key}", []).append(1000.0 * (mid - start))
            row.setdefault(f"landmarks_ms_{key}", []).append(1000.0 * (end - mid))
            row.setdefault("views", []).append(len(detector_pass.views))
    return {
        name: {
            "photos": len(row["views"]),
            "views_p50": p50(row["views"]),
            **{k: p50(v) for k, v in row.items() if k != "views"},
            **{
                f"photos_{k.split('_ms_')[1]}": len(v)
                for k, v in row.items()
                if k.startswith("detector_ms_")
            },
        }
        for name, row in out.items()
    }


def pose_pass_costs(frontend, pose_models, photos: dict[str, np.ndarray]) -> dict:
    """The pose pass on its own, on every photo after the default's palm passes: ms of the
    pose networks (detector, and pose landmarks when it finds a person), and of the re-crop
    and landmark passes on the pose hands the palm passes did not find; split by whether it
    found a hand."""
    from handtex.frontend.pipeline import HandFrontEnd
    from handtex.frontend.pose import covered, visible_hands

    front = HandFrontEnd(frontend.palm, frontend.landmarks, None, pose_models)
    s = front.settings
    row: dict[str, list[float]] = {}
    people_per_photo, crops = [], []
    for photo in photos.values():
        found = _palm_hands(front, photo)
        start = time.perf_counter()
        people = front.body.people(photo, s.pose_max_people)
        mid = time.perf_counter()
        boxes = [h.bbox for h in found]
        todo = [h for h in visible_hands(people, s.pose_hand_visibility) if not covered(h, boxes)]
        rects = front.body.hand_rects(photo, todo)
        hands = front.hands_from_rects(photo, rects, None, "pose", s.pose_presence_threshold)
        end = time.perf_counter()
        new = len(front._drop_duplicates(found + hands)) > len(found)  # a hand not found before
        key = "with_a_hand" if new else "without_a_hand"
        row.setdefault(f"detector_ms_{key}", []).append(1000.0 * (mid - start))
        row.setdefault(f"landmarks_ms_{key}", []).append(1000.0 * (end - mid))
        people_per_photo.append(len(people))
        crops.append(len(todo))
    return {
        "photos": len(photos),
        "views_p50": 1.0,
        "people_mean": round(float(np.mean(people_per_photo)), 2),
        "pose_hands_cropped_mean": round(float(np.mean(crops)), 2),
        **{k: p50(v) for k, v in row.items()},
        **{f"photos_{k.split('_ms_')[1]}": len(v) for k, v in row.items() if "detector" in k},
    }


def _palm_hands(front, photo):
    """The default's palm passes alone (the pose pass off)."""
    saved = front.body
    front.body = None
    try:
        return front.detect_hands(photo)
    finally:
        front.body = saved


def reconstruct_costs(args, labelled, unlabelled, photos) -> dict:
    """/reconstruct's ms p50 (core pipeline, texture and overlay), tiles off vs default,
    interleaved photo by photo: with the annotated box, and without a box for hands "one"
    (the service's default) and "all"."""
    from handtex.frontend.pipeline import FrontEndSettings
    from handtex.runtime.errors import NoHandFound
    from handtex.runtime.models import load_models
    from handtex.runtime.pipeline import Pipeline

    models = load_models(args.model_dir, args.threads, args.frontend_dir, pose=True)
    models.warm_up()
    pipelines = {
        "whole photo only": Pipeline(models, frontend=FrontEndSettings(tiling="never")),
        "default": Pipeline(models),
        "default + pose": Pipeline(models, frontend=FrontEndSettings(pose="auto")),
    }
    cases = [("with_box", e, e["bbox"], "one") for e in labelled]
    cases += [("without_box_one", e, None, "one") for e in labelled + unlabelled]
    cases += [("without_box_all", e, None, "all") for e in unlabelled]
    ms: dict[str, dict[str, list[float]]] = {}
    for label, e, box, hands in cases:
        for _ in range(args.repeat):
            for name, pipeline in pipelines.items():
                start = time.perf_counter()
                try:
                    pipeline.reconstruct_hands(
                        photos[e["image"]], "auto", None if box is None else np.asarray(box), hands
                    )
                except NoHandFound:
                    pass
                ms.setdefault(label, {}).setdefault(name, []).append(
                    1000.0 * (time.perf_counter() - start)
                )
    out = {}
    for label, per in ms.items():
        base, new = (np.array(per[k]) for k in ("whole photo only", "default"))
        out[label] = {
            "photos": len(base),
            "whole photo only_p50": p50(list(base)),
            "default_p50": p50(list(new)),
            "extra_ms_p50": p50(list(new - base)),
            "extra_ms_mean": round(float(np.mean(new - base)), 2),
            "default + pose_p50": p50(per["default + pose"]),
            "pose_extra_ms_p50": p50(list(np.array(per["default + pose"]) - new)),
            "pose_extra_ms_mean": round(float(np.mean(np.array(per["default + pose"]) - new)), 2),
        }
    return out


def write_sheet(unlabelled, photos, found, visible, args) -> dict:
    """The default's hands on the unlabelled photos (box, keypoints, pass and presence) and
    the visible centres counted by eye (white dots); git-ignored."""
    from PIL import Image, ImageDraw

    from bench.real import _fit_height, _rows
    from handtex.draw import draw_box, draw_skeleton

    tiles = []
    for e in unlabelled:
        photo = photos[e["image"]]
        img = Image.fromarray(photo.copy())
        width = max(2, round(max(photo.shape[:2]) / 400))
        for hand in found.get(e["image"], []):
            draw_skeleton(img, hand.keypoints, radius=1.5 * width, width=width)
            label = f"{hand.detector_pass} p{hand.presence:.2f}"
            draw_box(img, hand.bbox, (0, 200, 255), label, width)
        pen = ImageDraw.Draw(img)
        for x, y in visible.get(e["image"], []):
            r = 3 * width
            pen.ellipse([x - r, y - r, x + r, y + r], fill=(255, 255, 255), outline=(0, 0, 0))
        tiles.append(_fit_height(np.asarray(img), args.tile))
    if not tiles:
        return {}
    path = RESULTS / f"{args.output}_detected.png"
    RESULTS.mkdir(exist_ok=True)
    Image.fromarray(_rows(tiles)).save(path)
    return {"detected": shown_path(path)}


def markdown(report: dict) -> str:
    """The human-readable summary."""
    m = report["machine"]
    lines = [
        "# Detector recall, false hands and the cost of the tile passes (`python -m bench recall`)",
        "",
        f"Command: `{report['command']}`",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, onnxruntime {m['onnxruntime']}, load "
        f"{m['loadavg_1_5_15']} (shared with other jobs: compare times within this run only).",
        "",
        f"{report['annotated_hands']} annotated hands, {report['unlabelled_photos']} unlabelled "
        f"photos (hands visible counted by eye: bench/data/visible_hands.json), "
        f"{len(report['hand_free_photos'])} hand-free photos from "
        + ", ".join(f"`{f}`" for f in report["hand_free_folders"])
        + ".",
        "",
        f"| front end | recall, annotated (IoU >= {MATCH_IOU}) | unlabelled: correct / visible "
        "| unlabelled: false | hand-free: hands (photos) | detect_hands ms p50 "
        "(annotated / unlabelled / hand-free) | detector images, landmark crops per photo |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, v in report["variants"].items():
        a, u, f, c = v["annotated"], v["unlabelled"], v["hand_free"], v["cost"]
        t = c["detect_hands_ms_p50"]
        lines.append(
            f"| {name} | {a['recall']:.3f} ({round(a['recall'] * a['hands'])}/{a['hands']}) "
            f"| {u['correct']} / {u['visible']} | {u['false']} "
            f"| {f['hands_found']} ({f['photos_with_a_hand']}/{f['photos']}) "
            f"| {t['annotated']} / {t['unlabelled']} / {t['hand_free']} "
            f"| {c['detector_images_per_photo']}, {c['landmark_crops_per_photo']}"
            + (
                f"; pose: {c['pose_detector_calls_per_photo']} detector, "
                f"{c['pose_landmark_crops_per_photo']} pose crops, "
                f"{c['recrop_crops_per_photo']} re-crops"
                if c.get("pose_detector_calls_per_photo")
                else ""
            )
            + " |"
        )
    lines += [
        "",
        "Each detector pass on its own (every pass the default allows, run on every photo), "
        "ms p50:",
        "",
        "| pass | photos | views | detector + NMS, found a hand | detector + NMS, found none "
        "| landmark passes, found a hand | landmark passes, found none |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, p in report["passes"].items():
        lines.append(
            f"| {name} | {p['photos']} | {p['views_p50']} "
            f"| {p.get('detector_ms_with_a_hand')} ({p.get('photos_with_a_hand', 0)}) "
            f"| {p.get('detector_ms_without_a_hand')} ({p.get('photos_without_a_hand', 0)}) "
            f"| {p.get('landmarks_ms_with_a_hand')} | {p.get('landmarks_ms_without_a_hand')} |"
        )
    lines += [
        "",
        "/reconstruct (core pipeline, texture and overlay included, no HTTP), whole photo only "
        "against the default, photo by photo in turn, ms:",
        "",
        "| request | photos | whole photo only p50 | default p50 | extra p50 | extra mean |",
        "|---|---|---|---|---|---|",
    ]
    for label, r in report["reconstruct_ms"].items():
        lines.append(
            f"| {label} | {r['photos']} | {r['whole photo only_p50']} | {r['default_p50']} "
            f"| {r['extra_ms_p50']} | {r['extra_ms_mean']} |"
        )
    lines += [
        "",
        "The pose pass in /reconstruct: the default against the default + pose (auto), the "
        "same photos in the same turns, ms:",
        "",
        "| request | photos | default p50 | default + pose p50 | extra p50 | extra mean |",
        "|---|---|---|---|---|---|",
    ]
    for label, r in report["reconstruct_ms"].items():
        lines.append(
            f"| {label} | {r['photos']} | {r['default_p50']} | {r.get('default + pose_p50')} "
            f"| {r.get('pose_extra_ms_p50')} | {r.get('pose_extra_ms_mean')} |"
        )
    lines += ["", "Unlabelled photos, correct / found / visible per front end:", ""]
    names = list(report["variants"])
    lines += [
        "| photo | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    first = report["variants"][names[0]]["unlabelled"]["per_photo"]
    for image in first:
        cells = []
        for name in names:
            r = report["variants"][name]["unlabelled"]["per_photo"][image]
            cells.append(f"{r['correct']} / {r['found']} / {r['visible']}")
        lines.append(f"| {image} | " + " | ".join(cells) + " |")
    lines += ["", "Hand-free photos with a hand found:", ""]
    for name, v in report["variants"].items():
        lines.append(f"- {name}: {v['hand_free']['per_photo'] or 'none'}")
    if report.get("pictures"):
        lines += [
            "",
            "Picture (git-ignored: the photos are research-licensed): "
            + ", ".join(f"`{p}`" for p in report["pictures"].values()),
        ]
    lines.append("")
    return "\n".join(lines)
