"""Build MediaPipe's hand networks (and the body networks Holistic finds hands with) as ONNX,
from the pinned wheel.

The two real-world-trained hand networks we ship are inside the official `mediapipe==0.10.21`
wheel on PyPI (Apache-2.0): `mediapipe/modules/palm_detection/palm_detection_full.tflite` and
`mediapipe/modules/hand_landmark/hand_landmark_full.tflite`. This builder takes the wheel
(downloaded by pip, or a path), checks each `.tflite` against its pinned sha256, converts it
with our own converter (`handtex.assets.tflite_onnx`: fp32 weights, opset 17) and writes
`palm_detection_full.onnx`, `hand_landmark_full.onnx`, `provenance.json` and MediaPipe's
`LICENSE` (copied from the wheel) into `models/mediapipe/`; with them the body networks of
MediaPipe Holistic (`pose_detection.onnx`, `pose_landmark_full.onnx`, `hand_recrop.onnx`,
`BODY_MODELS`), from which `handtex.frontend.pose` derives hand regions. `--measure` also
records parity against the `.tflite` through LiteRT (`ai-edge-litert`, the `dev` extra) and
timings.

The committed graphs' contract (also in `models/mediapipe/README.md` and each graph's
`handtex.*` metadata): input `image` uint8 [B, H, W, 3] RGB, scaled to the model's float range
inside the graph ([0, 1] for both, as MediaPipe's ImageToTensorCalculator feeds them).
- palm detector (192 x 192): `box_regressors` [B, 2016, 18] raw, in 192-px units: per SSD anchor
  (dx, dy, w, h) of the palm box then 7 palm keypoints (dx, dy), x before y (MediaPipe's
  `reverse_output_order`), offsets from the anchor centre; `score_logits` [B, 2016] raw
  logits (MediaPipe applies a sigmoid after clipping to +-100).
- landmark network (224 x 224): `landmarks` [B, 21, 3] (x, y in input pixels, z as emitted:
  relative depth, same scale as x, origin near the wrist); `presence` [B] probability that a
  hand is in the crop (the graph ends in a sigmoid); `handedness` [B] probability that the
  crop shows a *right* hand as seen in the image (MediaPipe labels this score "Left",
  handedness.txt index 0, because it assumes a mirrored selfie image); `world_landmarks`
  [B, 21, 3] metres, origin at the hand's centre, in the crop's axes.

Needs the `mediapipe-build` extra; run once: `python -m handtex.assets build-mediapipe`.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import logging
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from handtex.assets.tflite_onnx import CONVERTER_NAME, CONVERTER_VERSION, OutputSpec
from handtex.onnx_format import ONNX_OPSET

log = logging.getLogger(__name__)

MEDIAPIPE_VERSION = "0.10.21"
WHEEL_REQUIREMENT = f"mediapipe=={MEDIAPIPE_VERSION}"
MODELS_DIR = Path(__file__).resolve().parents[2] / "models" / "mediapipe"
PROVENANCE_FILE = "provenance.json"
# handedness.txt's label order: the landmark network's handedness score is the first label's.
HANDEDNESS_LABELS_PATH = "mediapipe/modules/hand_landmark/handedness.txt"
HANDEDNESS_LABELS = ("Left", "Right")
# MediaPipe's Apache-2.0 text as the wheel ships it: copied next to the graphs it covers.
WHEEL_LICENSE_PATH = f"mediapipe-{MEDIAPIPE_VERSION}.dist-info/LICENSE"
LICENSE_FILE = "LICENSE"


@dataclass(frozen=True)
class MediaPipeModel:
    """One network in the wheel: where it is, its pinned hash and its ONNX contract."""

    name: str  # file stem, in the wheel and in models/mediapipe/
    wheel_path: str
    sha256: str
    input_size: int  # square input side, pixels
    input_range: tuple[float, float]  # what MediaPipe's graph config feeds it
    outputs: tuple[OutputSpec, ...]
    description: str
    # TFLite outputs we leave out (their branches pruned): what the front end never reads.
    unused_outputs: tuple[str, ...] = ()

    @property
    def onnx_file(self) -> str:
        return f"{self.name}.onnx"


PALM_DETECTOR = MediaPipeModel(
    name="palm_detection_full",
    wheel_path="mediapipe/modules/palm_detection/palm_detection_full.tflite",
    sha256="1b14e9422c6ad006cde6581a46c8b90dd573c07ab7f3934b5589e7cea3f89a54",
    input_size=192,
    input_range=(0.0, 1.0),  # palm_detection_cpu.pbtxt: output_tensor_float_range 0..1
    outputs=(
        OutputSpec(
            "Identity",
            "box_regressors",
            ("B", 2016, 18),
            "raw SSD regressors per anchor, 192-px units, x before y: palm box (dx, dy, w, h) "
            "from the anchor centre, then 7 palm keypoints (dx, dy) from the anchor centre",
        ),
        OutputSpec(
            "Identity_1",
            "score_logits",
            ("B", 2016),
            "raw palm score logit per anchor (sigmoid, after clipping to +-100, gives the score)",
        ),
    ),
    description="MediaPipe palm detector (full), 192x192 RGB crop -> 2016 SSD anchors",
)

HAND_LANDMARKS = MediaPipeModel(
    name="hand_landmark_full",
    wheel_path="mediapipe/modules/hand_landmark/hand_landmark_full.tflite",
    sha256="11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3",
    input_size=224,
    input_range=(0.0, 1.0),  # hand_landmark_cpu.pbtxt: output_tensor_float_range 0..1
    # hand_landmark_cpu.pbtxt splits the outputs in this order: landmarks, hand flag,
    # handedness, world landmarks; the TFLite names (conv_handflag, conv_handedness) agree.
    outputs=(
        OutputSpec(
            "Identity",
            "landmarks",
            ("B", 21, 3),
            "21 keypoints (OpenPose order): x, y in input pixels (0..224), z relative depth "
            "as emitted (pixel scale, smaller = nearer the camera)",
        ),
        OutputSpec(
            "Identity_1",
            "presence",
            ("B",),
            "probability that a hand is in the crop (already a sigmoid; MediaPipe keeps > 0.5)",
        ),
        OutputSpec(
            "Identity_2",
            "handedness",
            ("B",),
            "probability that the crop shows a right hand as seen in the image (MediaPipe's "
            "'Left' score, handedness.txt index 0, which assumes a mirrored selfie image)",
        ),
        OutputSpec(
            "Identity_3",
            "world_landmarks",
            ("B", 21, 3),
            "21 keypoints in metres, origin at the hand's centre, axes of the crop (x right, "
            "y down)",
        ),
    ),
    description="MediaPipe hand landmark network (full), 224x224 RGB crop -> 21 keypoints",
)

MODELS = (PALM_DETECTOR, HAND_LANDMARKS)

# Hand regions from the body, as MediaPipe Holistic finds them (issue 24): the pose detector,
# the pose landmark network and Holistic's hand re-crop network, from the same wheel. Their
# options are MediaPipe's graph configs as compiled into the wheel's framework bindings
# (PoseDetectionCpu, PoseLandmarkByRoiCpu, HandRecropByRoiCpu); the decoding and the ROI rules
# are `handtex.frontend.pose`.
POSE_DETECTOR = MediaPipeModel(
    name="pose_detection",
    wheel_path="mediapipe/modules/pose_detection/pose_detection.tflite",
    sha256="9ba9dd3d42efaaba86b4ff0122b06f29c4122e756b329d89dca1e297fd8f866c",
    input_size=224,
    input_range=(-1.0, 1.0),  # PoseDetectionCpu: output_tensor_float_range -1..1
    outputs=(
        OutputSpec(
            "Identity",
            "pose_regressors",
            ("B", 2254, 12),
            "raw SSD regressors per anchor, 224-px units, x before y: person box (dx, dy, w, "
            "h) from the anchor centre, then 4 keypoints (dx, dy) from the anchor centre: hip "
            "centre, a point on the full-body circle, shoulder centre, a point on the "
            "upper-body circle",
        ),
        OutputSpec(
            "Identity_1",
            "pose_logits",
            ("B", 2254),
            "raw person score logit per anchor (sigmoid, after clipping to +-100, gives the "
            "score; MediaPipe keeps >= 0.5)",
        ),
    ),
    description="MediaPipe pose detector, 224x224 RGB letterboxed photo -> 2254 SSD anchors",
)

POSE_LANDMARKS = MediaPipeModel(
    name="pose_landmark_full",
    wheel_path="mediapipe/modules/pose_landmark/pose_landmark_full.tflite",
    sha256="e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f",
    input_size=256,
    input_range=(0.0, 1.0),  # PoseLandmarkByRoiCpu: output_tensor_float_range 0..1
    # TensorsToPoseLandmarksAndSegmentation's split order: landmarks, pose flag,
    # segmentation, heatmap, world landmarks. The segmentation mask and the heatmaps
    # (MediaPipe refines x, y with them) are left out: the hand regions need neither, and
    # their decoders were 37 % of the network's time (58 -> 36 ms, one thread).
    unused_outputs=("Identity_2", "Identity_3"),
    outputs=(
        OutputSpec(
            "Identity",
            "pose_landmarks",
            ("B", 39, 5),
            "33 BlazePose keypoints and 6 auxiliary ones: x, y in input pixels (0..256), z "
            "relative depth (pixel scale), visibility logit, presence logit (MediaPipe applies "
            "a sigmoid to both)",
        ),
        OutputSpec(
            "Identity_1",
            "pose_presence",
            ("B",),
            "probability that a person is in the crop (already a sigmoid; MediaPipe keeps > 0.5)",
        ),
        OutputSpec(
            "Identity_4",
            "pose_world_landmarks",
            ("B", 39, 3),
            "the keypoints in metres, origin at the hips' centre, axes of the crop",
        ),
    ),
    description="MediaPipe pose landmark network (full), 256x256 RGB person crop -> 39 keypoints",
)

HAND_RECROP = MediaPipeModel(
    name="hand_recrop",
    wheel_path="mediapipe/modules/holistic_landmark/hand_recrop.tflite",
    sha256="67d996ce96f9d36fe17d2693022c6da93168026ab2f028f9e2365398d8ac7d5d",
    input_size=256,
    input_range=(0.0, 1.0),  # HandRecropByRoiCpu: output_tensor_float_range 0..1
    outputs=(
        OutputSpec(
            "output_crop",
            "recrop_keypoints",
            ("B", 2, 2),
            "2 points (x, y) in input pixels (0..256): the hand's centre, then a point whose "
            "distance from it is half the hand rect's side (Holistic turns centre -> point to "
            "point down, -90 degrees)",
        ),
    ),
    description="MediaPipe Holistic hand re-crop network, 256x256 RGB crop around a pose "
    "wrist -> 2 alignment points",
)

BODY_MODELS = (POSE_DETECTOR, POSE_LANDMARKS, HAND_RECROP)
ALL_MODELS = MODELS + BODY_MODELS


class ChecksumMismatch(ValueError):
    """A file in the wheel is not the one the pins name."""


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    return sha256_bytes(Path(path).read_bytes())


def download_wheel(dest: Path) -> Path:
    """`pip download --no-deps mediapipe==0.10.21` into dest; the wheel's path."""
    log.info("downloading %s with pip into %s", WHEEL_REQUIREMENT, dest)
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--no-deps",
        "--only-binary=:all:",
        "-q",
        WHEEL_REQUIREMENT,
        "-d",
        str(dest),
    ]
    subprocess.run(cmd, check=True)
    return find_wheel(dest)


def find_wheel(folder: Path) -> Path:
    """The pinned mediapipe wheel in folder (any platform tag: the models are the same)."""
    wheels = sorted(Path(folder).glob(f"mediapipe-{MEDIAPIPE_VERSION}-*.whl"))
    if not wheels:
        raise FileNotFoundError(f"no mediapipe-{MEDIAPIPE_VERSION}-*.whl in {folder}")
    return wheels[0]


def read_tflite(wheel: Path, model: MediaPipeModel) -> bytes:
    """The model's `.tflite` bytes from the wheel, after checking them against the pin."""
    with zipfile.ZipFile(wheel) as zf:
        try:
            data = zf.read(model.wheel_path)
        except KeyError:
            raise FileNotFoundError(f"{wheel.name} has no {model.wheel_path}") from None
    actual = sha256_bytes(data)
    if actual != model.sha256:
        raise ChecksumMismatch(
            f"{model.wheel_path} in {wheel.name}: sha256 {actual}, expected {model.sha256} "
            f"(the {WHEEL_REQUIREMENT} pin); refusing to convert an unknown model"
        )
    return data


def check_handedness_labels(wheel: Path) -> None:
    """The handedness statement above holds only for this label order: check it."""
    with zipfile.ZipFile(wheel) as zf:
        labels = tuple(zf.read(HANDEDNESS_LABELS_PATH).decode().split())
    if labels != HANDEDNESS_LABELS:
        raise ValueError(f"{HANDEDNESS_LABELS_PATH}: labels {labels}, expected {HANDEDNESS_LABELS}")


def model_metadata(model: MediaPipeModel, wheel: Path) -> dict[str, str]:
    """The `handtex.*` metadata props of one converted graph (all strings)."""
    size = model.input_size
    return {
        "handtex.model": model.name,
        "handtex.description": model.description,
        "handtex.input": f"image uint8 (B, {size}, {size}, 3) RGB, scaled to "
        f"[{model.input_range[0]:g}, {model.input_range[1]:g}] inside the graph",
        "handtex.input_size": str(size),
        "handtex.input_range": json.dumps(list(model.input_range)),
        "handtex.outputs": json.dumps({o.name: o.doc for o in model.outputs}),
        "handtex.output_shapes": json.dumps({o.name: list(o.shape) for o in model.outputs}),
        "handtex.source": WHEEL_REQUIREMENT,
        "handtex.source_wheel": wheel.name,
        "handtex.source_path": model.wheel_path,
        "handtex.source_sha256": model.sha256,
        "handtex.converter": CONVERTER_NAME,
        "handtex.converter_version": CONVERTER_VERSION,
        "handtex.opset": str(ONNX_OPSET),
        "handtex.license": "Apache-2.0",
        "handtex.license_holder": "The MediaPipe Authors (Google LLC)",
    } | (
        {"handtex.source_outputs_left_out": json.dumps(list(model.unused_outputs))}
        if model.unused_outputs
        else {}
    )


def convert_model(wheel: Path, model: MediaPipeModel):
    """Check and convert one network; an `onnx.ModelProto`."""
    from handtex.assets.tflite_onnx import convert_tflite

    data = read_tflite(wheel, model)
    log.info("%s: sha256 ok, converting %d bytes", model.wheel_path, len(data))
    return convert_tflite(
        data,
        model.outputs,
        input_range=model.input_range,
        graph_name=model.name,
        metadata=model_metadata(model, wheel),
        unused_outputs=model.unused_outputs,
    )


def build(wheel: Path, out: Path = MODELS_DIR) -> dict:
    """Convert both networks from the wheel into out; the provenance written beside them."""
    import onnx

    out.mkdir(parents=True, exist_ok=True)
    check_handedness_labels(wheel)
    with zipfile.ZipFile(wheel) as zf:
        license_text = zf.read(WHEEL_LICENSE_PATH)
    (out / LICENSE_FILE).write_bytes(license_text)
    provenance = {
        "source": {
            "requirement": WHEEL_REQUIREMENT,
            "wheel": wheel.name,
            "wheel_sha256": sha256_file(wheel),
            "license": "Apache-2.0",
            "license_file": LICENSE_FILE,
            "license_sha256": sha256_bytes(license_text),
        },
        "converter": {
            "name": CONVERTER_NAME,
            "version": CONVERTER_VERSION,
            "opset": ONNX_OPSET,
            "onnx": onnx.__version__,
        },
        "command": "python -m handtex.assets build-mediapipe",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "models": {},
    }
    for model in ALL_MODELS:
        proto = convert_model(wheel, model)
        path = out / model.onnx_file
        data = proto.SerializeToString()
        path.write_bytes(data)
        log.info("wrote %s (%.1f MB, %d nodes)", path, len(data) / 1e6, len(proto.graph.node))
        provenance["models"][model.name] = {
            "source_path": model.wheel_path,
            "source_sha256": model.sha256,
            "onnx": model.onnx_file,
            "onnx_sha256": sha256_bytes(data),
            "inputs": {"image": ["B", model.input_size, model.input_size, 3]},
            "outputs": {o.name: list(o.shape) for o in model.outputs},
        }
    write_provenance(out, provenance)
    return provenance


def write_provenance(out: Path, provenance: dict) -> None:
    path = out / PROVENANCE_FILE
    path.write_text(json.dumps(provenance, indent=2, sort_keys=False) + "\n")
    log.info("wrote %s", path)


def parity_inputs(size: int, seed: int = 0) -> np.ndarray:
    """The fixed parity set: uint8 [10, size, size, 3] RGB.

    Uniform noise (3), smooth low-frequency noise (2), black, white, a diagonal gradient, a
    checkerboard of 8-px squares and a skin-coloured disc on grey: flat areas, hard edges and
    saturated values as well as noise.
    """
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 256, (3, size, size, 3), dtype=np.uint8)
    coarse = rng.uniform(0, 255, (2, 8, 8, 3))
    smooth = np.kron(coarse, np.ones((1, size // 8, size // 8, 1)))[:, :size, :size]
    yy, xx = np.mgrid[0:size, 0:size]
    gradient = np.stack([xx, yy, (xx + yy) / 2], -1) * (255.0 / (size - 1))
    checker = ((yy // 8 + xx // 8) % 2)[..., None] * np.array([255.0, 255.0, 255.0])
    disc = np.full((size, size, 3), 128.0)
    disc[(yy - size / 2) ** 2 + (xx - size / 2) ** 2 < (size / 3) ** 2] = (224, 172, 140)
    flat = [np.zeros((size, size, 3)), np.full((size, size, 3), 255.0)]
    structured = np.stack([*smooth, *flat, gradient, checker, disc])
    return np.concatenate([noise, np.round(structured).astype(np.uint8)])


def litert_outputs(tflite_bytes: bytes, images: np.ndarray, model: MediaPipeModel, threads=2):
    """Run the original `.tflite` through LiteRT one image at a time.

    Returns:
        {onnx output name: float32 array shaped like the ONNX output for the whole batch}.
    """
    from ai_edge_litert.interpreter import Interpreter

    interp = Interpreter(model_content=tflite_bytes, num_threads=threads)
    interp.allocate_tensors()
    (inp,) = interp.get_input_details()
    by_name = {d["name"]: d["index"] for d in interp.get_output_details()}
    lo, hi = model.input_range
    results: dict[str, list] = {o.name: [] for o in model.outputs}
    for image in images:
        x = lo + image[None].astype(np.float32) * np.float32((hi - lo) / 255.0)
        interp.set_tensor(inp["index"], x)
        interp.invoke()
        for o in model.outputs:
            value = interp.get_tensor(by_name[o.tflite_name])
            results[o.name].append(value.reshape(o.shape[1:]))
    return {k: np.stack(v) for k, v in results.items()}


def onnx_session(path_or_bytes, threads: int = 2):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(path_or_bytes, opts, providers=["CPUExecutionProvider"])


def _median_ms(fns: dict, repeats: int) -> dict[str, float]:
    """Median ms of each callable over `repeats` calls, one callable after the other.

    Not interleaved: calls of one runtime right after the other's compete with its worker
    threads, which keep spinning for a while after a run (that doubled LiteRT's times here).
    A pause before each series lets them stop. On a shared machine, run it when it is idle.
    """
    out = {}
    for key, fn in fns.items():
        time.sleep(0.2)
        fn()  # warm-up: first calls allocate
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        out[key] = float(np.median(times) * 1e3)
    return out


def time_crops(tflite_bytes: bytes, session, images: np.ndarray, threads: int, repeats: int):
    """Median ms per crop: onnxruntime at B=1 and B=8, LiteRT at B=1 (its graph is batch 1)."""
    from ai_edge_litert.interpreter import Interpreter

    one, eight = images[:1], np.resize(images, (8, *images.shape[1:]))
    interp = Interpreter(model_content=tflite_bytes, num_threads=threads)
    interp.allocate_tensors()
    index = interp.get_input_details()[0]["index"]
    x = one.astype(np.float32) / 255.0

    def run_litert() -> None:
        interp.set_tensor(index, x)
        interp.invoke()

    ms = _median_ms(
        {
            "onnxruntime_b1_ms_per_crop": lambda: session.run(None, {"image": one}),
            "onnxruntime_b8_ms_per_crop": lambda: session.run(None, {"image": eight}),
            "litert_b1_ms_per_crop": run_litert,
        },
        repeats,
    )
    ms["onnxruntime_b8_ms_per_crop"] /= 8
    return ms


def measure(wheel: Path, out: Path = MODELS_DIR, threads: int = 2, repeats: int = 100) -> dict:
    """Parity (max |diff| per output on `parity_inputs`) and ms per crop, ONNX vs LiteRT."""
    report = {"threads": threads, "repeats": repeats, "models": {}}
    for model in ALL_MODELS:
        data = read_tflite(wheel, model)
        images = parity_inputs(model.input_size)
        session = onnx_session(str(out / model.onnx_file), threads)
        names = [o.name for o in model.outputs]
        ours = dict(zip(names, session.run(None, {"image": images}), strict=True))
        ref = litert_outputs(data, images, model, threads)
        diffs = {k: float(np.abs(ours[k] - ref[k]).max()) for k in ref}
        scales = {k: float(np.abs(ref[k]).max()) for k in ref}
        timing = time_crops(data, session, images, threads, repeats)
        report["models"][model.name] = {
            "inputs": int(len(images)),
            "max_abs_diff": diffs,
            "max_abs_reference": scales,
            **{k: round(v, 2) for k, v in timing.items()},
        }
        log.info("%s parity %s", model.name, {k: f"{v:.2e}" for k, v in diffs.items()})
        log.info("%s timing %s", model.name, {k: round(v, 2) for k, v in timing.items()})
    return report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        f"Convert MediaPipe's palm detector and hand landmark network (and Holistic's pose "
        f"detector, pose landmark network and hand re-crop network) from the pinned "
        f"{WHEEL_REQUIREMENT} wheel into ONNX graphs under --out, after checking each "
        f".tflite's sha256; writes {PROVENANCE_FILE} beside them. Needs the `mediapipe-build` "
        f"extra (and `dev` for --measure)."
    )
    parser.add_argument(
        "--wheel",
        type=Path,
        default=None,
        help="the mediapipe wheel, or a folder holding it (default: `pip download` it "
        "into a temporary folder)",
    )
    parser.add_argument(
        "--out", type=Path, default=MODELS_DIR, help=f"output folder (default {MODELS_DIR})"
    )
    parser.add_argument(
        "--measure",
        action="store_true",
        help="also compare every output with the .tflite through LiteRT on the fixed input "
        "set and time both (2 threads); recorded in provenance.json under 'measured'",
    )


def run(args: argparse.Namespace) -> None:
    needed = ["tflite", "onnx"] + (["onnxruntime", "ai_edge_litert"] if args.measure else [])
    missing = [name for name in needed if importlib.util.find_spec(name) is None]
    if missing:
        raise SystemExit(
            f"build-mediapipe needs {', '.join(missing)}: pip install -e '.[mediapipe-build]'"
            + (" and the `dev` extra for --measure" if args.measure else "")
        )
    with tempfile.TemporaryDirectory(prefix="handtex-mediapipe-") as tmp:
        if args.wheel is None:
            wheel = download_wheel(Path(tmp))
        elif args.wheel.is_dir():
            wheel = find_wheel(args.wheel)
        else:
            wheel = args.wheel
        log.info("wheel %s", wheel)
        provenance = build(wheel, args.out)
        if args.measure:
            provenance["measured"] = measure(wheel, args.out)
            write_provenance(args.out, provenance)
