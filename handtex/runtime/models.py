"""The ONNX models in onnxruntime, configured from their own metadata (export/onnx_export.py).

Five graphs: the regressor, the texture completer and the optional keypoint regressor in the
model folder, and MediaPipe's palm detector and landmark network (the front end).
`load_models(model_dir)` opens `regressor.onnx` and `texture_completer.onnx` (and
`keypoint_regressor.onnx` when present), reads their `handtex.*` metadata properties (crop
size, focal length, texture size, hand asset name and hash), loads that hand asset and
refuses to serve if the asset's hash or vertex count differ from what the regressor was
exported with (the mesh would be garbage). Sessions are CPU, `ORT_ENABLE_ALL`, `threads`
intra-op threads, the optimised graphs optionally cached on disk (`onnx_session`);
`InferenceSession.run` is thread-safe, so one `Models` serves concurrent
requests. With `spinning="alone"` each multi-thread graph gets a second session whose pool
threads spin within a run, taken only while one request computes (`LoadAwareSession`).
`warm_up()` runs each graph once so the first request does not pay for
onnxruntime's lazy initialisation.

The real-world front end (ARCHITECTURE.md section 5b) is converted to ONNX and committed
under `models/mediapipe/` (`python -m handtex.assets build-mediapipe`); `load_frontend` opens
it and checks its `handtex.*` metadata. It lives apart from the regressor and completer so
that a user's own `HANDTEX_MODEL_DIR` still gets the committed front end
(`HANDTEX_FRONTEND_DIR` overrides).
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from handtex.assets import HandAsset, load_asset
from handtex.completer_inputs import fill_feed, graph_surface_steps, surface_side, token_feed
from handtex.files import file_sha256
from handtex.onnx_format import (
    COMPLETER_PART_MODEL,
    COMPLETER_PARTS,
    PART_KEY,
    REGRESSOR_INPUT_NAME,
    REGRESSOR_OUTPUT_NAMES,
    TOKEN_SIDE_KEY,
    WHOLE_SHA256_KEY,
    completer_part_name,
)
from handtex.surface_fill import SurfaceGraph, SurfaceSteps

log = logging.getLogger(__name__)

REGRESSOR_FILE = "regressor.onnx"
COMPLETER_FILE = "texture_completer.onnx"
KEYPOINT_REGRESSOR_FILE = "keypoint_regressor.onnx"
KEYPOINT_OUTPUTS = ("cam", "crop_center", "crop_size", "global_orient", "hand_pose", "betas")
PALM_FILE = "palm_detection_full.onnx"
LANDMARK_FILE = "hand_landmark_full.onnx"
LANDMARK_OUTPUTS = ("landmarks", "presence", "handedness", "world_landmarks")
PALM_OUTPUTS = ("box_regressors", "score_logits")
FRONTEND_HINT = (
    "rebuild them with `python -m handtex.assets build-mediapipe --out DIR` (needs the "
    "mediapipe-build extra) or point HANDTEX_FRONTEND_DIR at the committed models/mediapipe"
)
EXPORT_HINT = (
    "export them with `python -m export all --out DIR` (needs the train and export extras) "
    "or point HANDTEX_MODEL_DIR at a folder that has them"
)


class ModelError(RuntimeError):
    """The model folder cannot be served; the message says what to fix."""


@dataclass
class ModelFile:
    """One ONNX file: path, size, content hash and its `handtex.*` metadata."""

    path: Path
    size_bytes: int
    sha256: str
    metadata: dict[str, str]
    inputs: dict[str, list]
    outputs: dict[str, list]

    def describe(self) -> dict:
        """JSON-able description for /v1/info (JSON-valued metadata decoded)."""
        meta = {}
        for key, value in self.metadata.items():
            name = key.removeprefix("handtex.")
            try:
                meta[name] = json.loads(value)
            except ValueError:
                meta[name] = value
        return {
            "file": self.path.name,
            "size_bytes": self.size_bytes,
            "sha256": self.sha256,
            "inputs": self.inputs,
            "outputs": self.outputs,
            "metadata": meta,
        }


SPINNING_CHOICES = ("never", "alone")


def session_options(threads: int | None, spin: bool = False):
    """The options every HandTex session runs with (CPU provider); `spin`: the pool's
    threads spin-wait between the parallel sections of a run, and stop when it ends."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        opts.intra_op_num_threads = threads
    # One request's graphs run one after another and each graph is a chain (no branches worth
    # running in parallel), so inter-op threads would only wait; the cores go to intra-op.
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    # A request runs four sessions one after another; a session's pool threads that spin-wait
    # after its run steal the cores from the next one (measured: /reconstruct's models 135 ->
    # 87 ms on 2 cores without spinning, the regressor alone 36 -> 24 ms). Spinning only
    # inside a run (force_spinning_stop) saves the wake-ups between its parallel sections.
    opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
    if spin:
        opts.add_session_config_entry("session.force_spinning_stop", "1")
    opts.log_severity_level = 3  # unused-initializer notices are the exporter's, not ours
    return opts


class Traffic:
    """How many requests are computing at once (`Pipeline.slot` counts them): what a
    `LoadAwareSession` reads to choose its session."""

    def __init__(self) -> None:
        self._computing = 0
        self._lock = threading.Lock()

    @contextmanager
    def request(self) -> Iterator[None]:
        """Count one request computing while inside."""
        with self._lock:
            self._computing += 1
        try:
            yield
        finally:
            with self._lock:
                self._computing -= 1

    @property
    def alone(self) -> bool:
        """At most one request computing (none: a caller outside any slot, e.g. the batch
        door, which runs one photo at a time)."""
        return self._computing <= 1


class LoadAwareSession:
    """Two sessions of one graph: `eager`, whose pool threads spin within a run, while one
    request computes alone; `quiet`, which never spins, while several share the cores.

    Why: spinning inside a run saves the pool's wake-ups between a graph's parallel sections:
    /reconstruct alone on the dev photos went 52.4 -> 48.5 ms without a box (palm detector
    9.7 -> 8.4 ms, landmark network 20.8 -> 18.6, completer 25.1 -> 23.0). Sessions that
    always spin take the cores from a second request: with four clients, throughput fell
    from 13.3 to 10.7 requests/s, hence the quiet twin (bench/results/issue25.md, fifth
    session). Attributes other than `run` are `quiet`'s (the inputs, outputs and metadata
    are the same graph's)."""

    def __init__(self, quiet, eager, traffic: Traffic) -> None:
        self.quiet, self.eager, self.traffic = quiet, eager, traffic

    def run(self, output_names, input_feed, run_options=None):
        session = self.eager if self.traffic.alone else self.quiet
        return session.run(output_names, input_feed, run_options)

    def __getattr__(self, name: str):
        return getattr(self.quiet, name)


def _cpu_key() -> str:
    """What an ORT_ENABLE_ALL graph depends on besides the model: onnxruntime's version and
    the CPU (its NCHWc blocking and kernels follow the instruction set)."""
    import hashlib
    import platform

    import onnxruntime as ort

    try:
        cpu = "".join(
            line
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith(("model name", "flags"))
        )
    except OSError:
        cpu = platform.processor()
    text = f"{ort.__version__}|{platform.machine()}|{cpu}"
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def cached_graph_path(path: Path, cache_dir: Path) -> Path:
    """Where the optimised graph of `path` is cached: keyed by the model's content, the
    onnxruntime version and the CPU, so a changed model or machine never reads a stale one."""
    return Path(cache_dir) / f"{path.stem}.{file_sha256(path)[:16]}.{_cpu_key()}.ort.onnx"


def onnx_session(
    path: Path,
    threads: int | None,
    hint: str | None = None,
    cache_dir: Path | None = None,
    traffic: Traffic | None = None,
):
    """An onnxruntime CPU session on `path` with `session_options(threads)`; with `traffic`
    and more than one thread, a `LoadAwareSession` of it and a spinning twin (both from the
    same cached graph).

    With `cache_dir`, the graph onnxruntime optimises (ORT_ENABLE_ALL: constant folding,
    fusions, the NCHWc layout) is saved there on the first load and later loads open the
    saved graph with the optimiser off: the same nodes, without the optimiser's start-up cost
    (bench/results/networks.md, startup). The saved graph is specific to this onnxruntime and CPU
    (`cached_graph_path`), which is why it is a cache and not a committed file.

    Raises:
        ModelError: onnxruntime cannot load the file (the message ends with `hint`).
    """
    quiet = _open_session(path, session_options(threads), hint, cache_dir)
    return with_spinning_twin(quiet, path, threads, hint, cache_dir, traffic)


def with_spinning_twin(
    quiet,
    path: Path,
    threads: int | None,
    hint: str | None = None,
    cache_dir: Path | None = None,
    traffic: Traffic | None = None,
):
    """`onnx_session`'s second half: the `quiet` session of `path` with its spinning twin
    (a `LoadAwareSession`), or `quiet` itself without `traffic` or with one thread."""
    if traffic is None or threads == 1:  # one thread: no pool, nothing to spin
        return quiet
    eager = _open_session(path, session_options(threads, spin=True), hint, cache_dir)
    return LoadAwareSession(quiet, eager, traffic)


def _open_session(path: Path, opts, hint: str | None, cache_dir: Path | None):
    """`onnx_session`'s one session with `opts`, through the graph cache."""
    import onnxruntime as ort

    source, partial = Path(path), None
    if cache_dir is not None:
        cached = cached_graph_path(source, cache_dir)
        if cached.is_file():
            opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
            source = cached
        else:
            try:
                Path(cache_dir).mkdir(parents=True, exist_ok=True)
                # written under a temporary name and renamed, so a concurrent start never
                # reads a half-written graph
                partial = cached.with_suffix(f".{os.getpid()}.partial")
                opts.optimized_model_filepath = str(partial)
            except OSError as err:  # an unwritable cache: serve anyway, optimising each start
                log.warning("no optimised-graph cache in %s: %s", cache_dir, err)
    try:
        session = ort.InferenceSession(str(source), opts, providers=["CPUExecutionProvider"])
    except Exception as err:  # noqa: BLE001 - onnxruntime raises its own exception types
        why = f"{source}: onnxruntime cannot load it ({err}); {hint or EXPORT_HINT}"
        raise ModelError(why) from err
    if partial is not None:
        try:
            os.replace(partial, cached)
            log.info("cached the optimised graph of %s in %s", path, cached)
        except OSError as err:
            log.warning("could not cache the optimised graph of %s: %s", path, err)
    return session


def model_file(path: Path, sess) -> ModelFile:
    """The `ModelFile` of `path`, opened as the onnxruntime session `sess`."""
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    return ModelFile(
        path=path,
        size_bytes=path.stat().st_size,
        sha256=file_sha256(path),
        metadata=meta,
        inputs={i.name: list(i.shape) for i in sess.get_inputs()},
        outputs={o.name: list(o.shape) for o in sess.get_outputs()},
    )


def _meta(file: ModelFile, key: str) -> str:
    try:
        return file.metadata[f"handtex.{key}"]
    except KeyError as err:
        raise ModelError(
            f"{file.path}: metadata property handtex.{key} is missing; it was not written by "
            f"`python -m export`, {EXPORT_HINT}"
        ) from err


@dataclass
class CompleterParts:
    """The texture completer cut in two (`handtex.onnx_format.COMPLETER_PARTS`, written by
    `python -m export`): `samples` reads only uv, rgb and valid; `fills` reads its outputs and
    the classical fills. Run in turn they give the whole graph's texture (`run`), and the fills
    can be computed while the first part runs (`Models.start_complete`)."""

    samples: object  # onnxruntime sessions (or anything with their `run`)
    fills: object
    samples_file: ModelFile
    fills_file: ModelFile
    # the threads that compute the fills while the first part runs; two: the fills of two
    # concurrent requests (the service's default concurrency)
    pool: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(2, thread_name_prefix="handtex-fills")
    )

    def start(
        self, samples: dict[str, np.ndarray], fills: Callable[..., dict], *args
    ) -> Callable[[], np.ndarray]:
        """`run` begun: `fills(*args)` submitted to `pool` now; returns the call that runs
        the first part on the `samples` feed meanwhile, then the second."""
        future = self.pool.submit(fills, *args)
        return lambda: self.run(samples, future.result)

    def run(
        self, samples: dict[str, np.ndarray], fills: Callable[[], dict[str, np.ndarray]]
    ) -> np.ndarray:
        """(B, 3, T, T) textures: the first part on the `samples` feed (`sample_feed`), then
        the second on its outputs and `fills()` (called once the first part is done: a
        future's `result` waits for fills computed meanwhile)."""
        first = dict(zip(self.samples_file.outputs, self.samples.run(None, samples), strict=True))
        rest = {**samples, **fills(), **first}
        feed = {name: rest[name] for name in self.fills_file.inputs}
        (texture,) = self.fills.run(["texture"], feed)
        return texture

    @property
    def whole_sha256(self) -> str:
        """The sha256 of the graph file they were cut from (`load_completer_parts` checked
        both parts name the same)."""
        return self.samples_file.metadata[WHOLE_SHA256_KEY]


@dataclass
class FrontEndModels:
    """MediaPipe's two networks as plain callables (`handtex.frontend` takes callables, so the
    numpy core never sees onnxruntime). Inputs are uint8 RGB crops; scaling is in the graphs.

    Attributes:
        palm_size, landmark_size: input sides (192 and 224 for the *full* models).
    """

    palm_session: object
    landmark_session: object
    palm_file: ModelFile
    landmark_file: ModelFile
    palm_size: int
    landmark_size: int
    # Two one-thread sessions of the landmark network and the pool that runs them at once:
    # a call with several crops runs as two halves side by side (`landmarks`).
    landmark_halves: tuple = ()
    _pool: ThreadPoolExecutor | None = None
    # MediaPipe Holistic's body networks (`load_pose_models`), for the front end's hand
    # regions from the body; None: no pose pass.
    pose: object | None = None

    def palm(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, 192, 192, 3) uint8 letterboxed photos -> raw (B, 2016, 18) box regressors and
        (B, 2016) score logits, float32 as the network gives them (the decoder takes the few
        anchors that score to float64)."""
        boxes, logits = self.palm_session.run(list(PALM_OUTPUTS), {"image": images})
        return boxes, logits.reshape(len(images), -1)

    def landmarks(self, images: np.ndarray) -> dict[str, np.ndarray]:
        """(B, 224, 224, 3) uint8 crops -> landmarks (B, 21, 3) crop pixels, presence (B,),
        handedness (B,), world_landmarks (B, 21, 3) metres (float64).

        With `landmark_halves`, B >= 2 crops run as two halves at once, one thread each
        instead of one batched call split op by op between two threads: 10 % faster per call
        at B = 4 alone, no measurable change inside /reconstruct on a shared 2-core machine
        (bench/results/issue25.md), hence off by default."""
        names = list(LANDMARK_OUTPUTS)
        if self.landmark_halves and len(images) >= 2:
            k = (len(images) + 1) // 2
            parts = [
                self._pool.submit(session.run, names, {"image": part})
                for session, part in zip(
                    self.landmark_halves, (images[:k], images[k:]), strict=True
                )
            ]
            halves = [p.result() for p in parts]
            outs = [np.concatenate(pair) for pair in zip(*halves, strict=True)]
        else:
            outs = self.landmark_session.run(names, {"image": images})
        return {n: o.astype(np.float64) for n, o in zip(LANDMARK_OUTPUTS, outs, strict=True)}

    def warm_up(self) -> dict[str, float]:
        start = time.perf_counter()
        self.palm(np.zeros((1, self.palm_size, self.palm_size, 3), np.uint8))
        mid = time.perf_counter()
        self.landmarks(np.zeros((1, self.landmark_size, self.landmark_size, 3), np.uint8))
        if self.landmark_halves:  # the two one-thread sessions allocate on their first call
            self.landmarks(np.zeros((2, self.landmark_size, self.landmark_size, 3), np.uint8))
        end = time.perf_counter()
        times = {"palm_detector": 1000 * (mid - start), "landmarks": 1000 * (end - mid)}
        if self.pose is not None:  # the body networks allocate on their first call too
            self.pose.detector(np.zeros((1, 224, 224, 3), np.uint8))
            self.pose.landmarks(np.zeros((1, 256, 256, 3), np.uint8))
            self.pose.recrop(np.zeros((1, 256, 256, 3), np.uint8))
            times["pose_networks"] = 1000 * (time.perf_counter() - end)
        return times

    def describe(self) -> dict:
        return {
            "palm_detector": self.palm_file.describe(),
            "hand_landmarks": self.landmark_file.describe(),
        }


def default_frontend_dir(model_dir: Path) -> Path:
    """`model_dir/mediapipe` when it has the front end, else the checkout's models/mediapipe."""
    own = Path(model_dir) / "mediapipe"
    if (own / PALM_FILE).is_file():
        return own
    return Path(__file__).resolve().parents[2] / "models" / "mediapipe"


POSE_DETECTOR_FILE = "pose_detection.onnx"
POSE_LANDMARK_FILE = "pose_landmark_full.onnx"
HAND_RECROP_FILE = "hand_recrop.onnx"
POSE_FILES = (POSE_DETECTOR_FILE, POSE_LANDMARK_FILE, HAND_RECROP_FILE)


def load_pose_models(
    frontend_dir: str | Path,
    threads: int | None = None,
    cache_dir: Path | None = None,
    traffic: Traffic | None = None,
):
    """MediaPipe Holistic's body networks in `frontend_dir` as `handtex.frontend.pose`'s
    `PoseModels` callables (the front end's hand regions from the body), or None when the
    folder lacks any of them (a front end without the pose pass); `traffic`: see
    `onnx_session`."""
    from handtex.frontend.pose import PoseModels

    paths = [Path(frontend_dir) / name for name in POSE_FILES]
    if not all(p.is_file() for p in paths):
        return None
    detector, landmarks, recrop = (
        onnx_session(p, threads, FRONTEND_HINT, cache_dir, traffic) for p in paths
    )

    def detect(images: np.ndarray):
        regressors, logits = detector.run(["pose_regressors", "pose_logits"], {"image": images})
        return regressors, logits.reshape(len(images), -1)

    def read(images: np.ndarray) -> dict[str, np.ndarray]:
        names = ["pose_landmarks", "pose_presence"]
        return dict(zip(names, landmarks.run(names, {"image": images}), strict=True))

    def point(images: np.ndarray) -> np.ndarray:
        return recrop.run(["recrop_keypoints"], {"image": images})[0]

    return PoseModels(detect, read, point)


def load_frontend(
    frontend_dir: str | Path,
    threads: int | None = None,
    cache_dir: Path | None = None,
    split_crops: bool = False,
    traffic: Traffic | None = None,
) -> FrontEndModels:
    """Open the palm detector and the landmark network in `frontend_dir` (optimised graphs
    cached in `cache_dir`, spinning while `traffic` is alone: see `onnx_session`); with
    `split_crops`, also two one-thread landmark sessions that run the halves of a multi-crop
    call at once (`FrontEndModels.landmarks`).

    Raises:
        ModelError: a file is missing or unreadable, or its metadata is not HandTex's.
    """
    frontend_dir = Path(frontend_dir)
    paths = {name: frontend_dir / name for name in (PALM_FILE, LANDMARK_FILE)}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise ModelError(f"missing front-end model(s): {', '.join(missing)}; {FRONTEND_HINT}")
    sessions = {
        n: onnx_session(p, threads, FRONTEND_HINT, cache_dir, traffic) for n, p in paths.items()
    }
    files = {n: model_file(paths[n], sessions[n]) for n in paths}
    sizes = {}
    for name, outputs in ((PALM_FILE, PALM_OUTPUTS), (LANDMARK_FILE, LANDMARK_OUTPUTS)):
        file = files[name]
        lacking = sorted(set(outputs) - set(file.outputs)) + sorted({"image"} - set(file.inputs))
        if lacking:
            raise ModelError(
                f"{file.path}: no {', '.join(lacking)} in the graph; it is not "
                f"HandTex's conversion; {FRONTEND_HINT}"
            )
        expected = name.removesuffix(".onnx")
        if file.metadata.get("handtex.model") != expected:
            raise ModelError(
                f"{file.path}: metadata says it is a "
                f"{file.metadata.get('handtex.model')!r}, expected {expected!r}; "
                f"{FRONTEND_HINT}"
            )
        sizes[name] = int(file.inputs["image"][1])
    halves, pool = (), None
    if split_crops:
        halves = tuple(
            onnx_session(paths[LANDMARK_FILE], 1, FRONTEND_HINT, cache_dir) for _ in range(2)
        )
        pool = ThreadPoolExecutor(2, thread_name_prefix="handtex-landmarks")
    return FrontEndModels(
        palm_session=sessions[PALM_FILE],
        landmark_session=sessions[LANDMARK_FILE],
        palm_file=files[PALM_FILE],
        landmark_file=files[LANDMARK_FILE],
        palm_size=sizes[PALM_FILE],
        landmark_size=sizes[LANDMARK_FILE],
        landmark_halves=halves,
        _pool=pool,
    )


@dataclass
class Models:
    """Loaded sessions plus what their metadata says.

    Attributes:
        crop_size: regressor input side (pixels); focal_length: crop-space focal length.
        texture_size: completer output side; asset: the hand asset both models use.
    """

    regressor_session: object
    completer_session: object
    regressor_file: ModelFile
    completer_file: ModelFile
    asset: HandAsset
    crop_size: int
    focal_length: float
    texture_size: int
    threads: int | None
    frontend: FrontEndModels
    keypoint_session: object | None = None
    keypoint_file: ModelFile | None = None
    # The completer in two parts, when the model folder has them (`load_completer_parts`).
    completer_parts: CompleterParts | None = None
    # The layout side the graph's transformer reads the samples merged at (its
    # `handtex.token_side`; 0: every sample its own token; `handtex.completer_inputs`).
    token_side: int = 0
    # How the graph's surface fill is made, as it was trained (`graph_surface_steps`); None:
    # a graph without a surface input.
    surface_steps: SurfaceSteps | None = None
    warmup_ms: dict[str, float] = field(default_factory=dict)
    # What `Pipeline.slot` counts and the sessions of `spinning="alone"` read.
    traffic: Traffic = field(default_factory=Traffic)
    spinning: str = "never"

    def regress_keypoints(
        self, keypoints_2d: np.ndarray, world: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The keypoint regressor (`keypoint_regressor.onnx`, contract in
        export/keypoint_export.py) on a *right* hand: keypoints_2d (B, 21, 2) image pixels,
        world (B, 21, 3) metres -> cam, crop_center, crop_size, global_orient, hand_pose,
        betas (float64)."""
        feed = {
            "keypoints_2d": np.ascontiguousarray(keypoints_2d, np.float32),
            "world_landmarks": np.ascontiguousarray(world, np.float32),
        }
        outs = self.keypoint_session.run(list(KEYPOINT_OUTPUTS), feed)
        return {n: o.astype(np.float64) for n, o in zip(KEYPOINT_OUTPUTS, outs, strict=True)}

    def regress(self, crops: np.ndarray) -> dict[str, np.ndarray]:
        """(B, crop, crop, 3) uint8 RGB crops -> the regressor's outputs by name (float64)."""
        outs = self.regressor_session.run(
            list(REGRESSOR_OUTPUT_NAMES), {REGRESSOR_INPUT_NAME: crops}
        )
        return {n: o.astype(np.float64) for n, o in zip(REGRESSOR_OUTPUT_NAMES, outs, strict=True)}

    def complete(self, uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """uv (B, L, 2), rgb (B, L, 3) in [0, 1], valid (B, L) -> textures (B, 3, T, T)."""
        return self.start_complete(uv, rgb, valid)()

    def start_complete(
        self, uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray
    ) -> Callable[[], np.ndarray]:
        """`complete` begun: returns the call that finishes it, (B, 3, T, T) textures.

        With the completer's parts, the fills are submitted to their threads now and the call
        runs the first part meanwhile, then the second. Why: the fills are numpy on one core
        (the extended surface fill about 10 ms), and onnxruntime's two threads leave the other
        core idle often enough that, computed beside the first part, they cost almost nothing:
        the same texture (to the bit here), and /reconstruct's completer stage on the dev
        photos 3-8 ms shorter in three runs (bench/results/completer_parts.md). Without the
        parts, the whole graph's feed is built now, before the caller starts any helper
        thread (numpy work that holds the GIL: the two would take turns), and the call runs
        the graph."""
        parts = self.completer_parts
        if parts is None:
            feed = self.completer_inputs(uv, rgb, valid)
            return lambda: self.run_completer(feed)
        # parts of another graph than the one described (a copy of these models with its
        # completer swapped, as a bench makes) must never run in its place
        if parts.whole_sha256 != self.completer_file.sha256:
            raise ModelError(
                f"the completer parts were cut from another graph than {self.completer_file.path}"
                " (sha256 differs): give a swapped completer its own parts or none"
            )
        return parts.start(self.token_feed(uv, rgb, valid), self.completer_fills, uv, rgb, valid)

    def token_feed(
        self, uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The samples' part of the graph's feed, merged at `token_side` (`token_feed`)."""
        return token_feed(uv, rgb, valid, self.token_side)

    def completer_fills(
        self, uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The fills the completer graph declares for these samples (`fill_feed`)."""
        return fill_feed(
            self.completer_file.inputs,
            uv,
            rgb,
            valid,
            self.texture_size,
            lambda: self.surface_graph,
            self.surface_steps,
        )

    def completer_inputs(
        self, uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The whole completer graph's feed for these samples (numpy): its tokens
        (`token_feed`) and the fills a residual completer declares from every sample (issue
        23), `handtex.completer_inputs`."""
        return {**self.token_feed(uv, rgb, valid), **self.completer_fills(uv, rgb, valid)}

    def run_completer(self, feed: dict[str, np.ndarray]) -> np.ndarray:
        """(B, 3, T, T) textures of a `completer_inputs` feed (`complete`'s second half)."""
        (texture,) = self.completer_session.run(["texture"], feed)
        return texture

    @cached_property
    def surface_graph(self) -> SurfaceGraph:
        """The asset's layout as a `SurfaceGraph` at the side the completer's surface input
        declares (the texture's, or the head's half), built on first use (0.4 s at 112,
        0.9 s at 224; the warm-up's completer run builds it for a graph that takes it, so
        requests only read it)."""
        side = surface_side(self.completer_file.inputs, self.texture_size)
        return SurfaceGraph.of_asset(self.asset, side)

    def warm_up(self) -> dict[str, float]:
        """Run each graph once (onnxruntime allocates lazily); returns ms per model. With
        `spinning="alone"` the sessions for concurrent requests are warmed up as well."""
        self.warmup_ms = self._run_each()
        if self.spinning == "alone":
            with self.traffic.request(), self.traffic.request():  # as if two computed
                self._run_each()
        return self.warmup_ms

    def _run_each(self) -> dict[str, float]:
        start = time.perf_counter()
        self.regress(np.zeros((1, self.crop_size, self.crop_size, 3), np.uint8))
        mid = time.perf_counter()
        self.complete(np.full((1, 64, 2), 0.5), np.full((1, 64, 3), 0.5), np.ones((1, 64), bool))
        end = time.perf_counter()
        ms = {
            "regressor": 1000 * (mid - start),
            "completer": 1000 * (end - mid),
            **self.frontend.warm_up(),
        }
        if self.keypoint_session is not None:
            start = time.perf_counter()
            self.regress_keypoints(np.zeros((1, 21, 2)), np.zeros((1, 21, 3)))
            ms["keypoint_regressor"] = 1000 * (time.perf_counter() - start)
        return ms

    def describe(self) -> dict:
        """/v1/info's `models` section."""
        import onnxruntime as ort

        return {
            "regressor": self.regressor_file.describe(),
            "texture_completer": self.completer_file.describe(),
            **self.frontend.describe(),
            "keypoint_regressor": self.keypoint_file.describe() if self.keypoint_file else None,
            # served in two parts (the fills computed while the first runs), or whole
            "texture_completer_parts": (
                {
                    "samples": self.completer_parts.samples_file.describe(),
                    "fills": self.completer_parts.fills_file.describe(),
                }
                if self.completer_parts is not None
                else None
            ),
            "asset": {
                "name": self.asset.name,
                "sha256": self.asset.sha256,
                "num_vertices": self.asset.num_vertices,
                "num_faces": self.asset.num_faces,
                "num_uvs": int(len(self.asset.uvs)),
            },
            "crop_size": self.crop_size,
            "focal_length": self.focal_length,
            "texture_size": self.texture_size,
            "onnxruntime": ort.__version__,
            "threads": self.threads,
            "spinning": self.spinning,
            "warmup_ms": {k: round(v, 1) for k, v in self.warmup_ms.items()},
        }


def completer_feeding(file: ModelFile) -> dict:
    """How the service feeds the completer graph `file`, from its metadata, as `Models`
    fields: `token_side` (`TOKEN_SIDE_KEY`) and `surface_steps` (`graph_surface_steps`). A
    caller that swaps the completer of a `Models` must swap these with it."""
    token_side = file.metadata.get(TOKEN_SIDE_KEY, "0")
    if not token_side.isdigit():
        raise ModelError(f"{file.path}: {TOKEN_SIDE_KEY} is {token_side!r}, not a side >= 0")
    try:
        steps = graph_surface_steps(file.inputs, file.metadata)
    except ValueError as err:  # json's decode error is a ValueError too
        raise ModelError(f"{file.path}: its surface fill's steps: {err}; {EXPORT_HINT}") from err
    return {"token_side": int(token_side), "surface_steps": steps}


def load_models(
    model_dir: str | Path,
    threads: int | None = None,
    frontend_dir: str | Path | None = None,
    cache_dir: str | Path | None = None,
    split_crops: bool = False,
    pose: bool = False,
    spinning: str = "never",
    runs_regressor: bool = False,
) -> Models:
    """Open both graphs in `model_dir` and check that they fit together and fit the asset;
    open the front end in `frontend_dir` (default: `default_frontend_dir(model_dir)`); with
    `cache_dir`, every optimised graph is cached there (`onnx_session`); `split_crops`: see
    `load_frontend`; `pose`: also open the body networks there (`load_pose_models`), when
    present; `spinning` (`SPINNING_CHOICES`): "alone" gives every multi-thread graph a
    spinning twin for the times one request computes alone (`LoadAwareSession`), except the
    image regressor unless `runs_regressor` (requests make their meshes with it, the
    pipeline's `mesh="regressor"`): by default they fit them, and a twin of its 33 MB graph
    cost about 42 MB of memory and 0.2-0.3 s of start-up for nothing. Without the twin the
    regressor still runs, on its quiet session.

    Raises:
        ModelError: a file is missing, unreadable, lacks HandTex metadata, or the models
            disagree with each other or with the hand asset.
    """
    if spinning not in SPINNING_CHOICES:
        raise ValueError(f"spinning: expected one of {SPINNING_CHOICES}, got {spinning!r}")
    model_dir = Path(model_dir)
    cache_dir = Path(cache_dir) if cache_dir is not None else None
    traffic = Traffic()
    spins = traffic if spinning == "alone" else None
    paths = {name: model_dir / name for name in (REGRESSOR_FILE, COMPLETER_FILE)}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise ModelError(f"missing model file(s): {', '.join(missing)}; {EXPORT_HINT}")
    reg_sess = onnx_session(
        paths[REGRESSOR_FILE],
        threads,
        cache_dir=cache_dir,
        traffic=spins if runs_regressor else None,
    )
    # the whole completer's spinning twin waits for `load_completer_parts` (below): requests
    # run the parts when they are there, and the whole graph needs no twin then
    com_sess = onnx_session(paths[COMPLETER_FILE], threads, cache_dir=cache_dir)
    reg = model_file(paths[REGRESSOR_FILE], reg_sess)
    com = model_file(paths[COMPLETER_FILE], com_sess)
    for file, kind in ((reg, "regressor"), (com, "texture_completer")):
        if _meta(file, "model") != kind:
            raise ModelError(
                f"{file.path}: metadata says it is a {_meta(file, 'model')!r}, expected {kind!r}"
            )
    asset_name = _meta(reg, "asset_name")
    try:
        asset = load_asset(asset_name)
    except (FileNotFoundError, ValueError) as err:
        raise ModelError(f"{reg.path}: its hand asset {asset_name!r} is missing: {err}") from err
    for file in (reg, com):
        if _meta(file, "asset_sha256") != asset.sha256:
            raise ModelError(
                f"{file.path} was exported for a different {asset_name!r} hand asset "
                f"(sha256 {_meta(file, 'asset_sha256')[:12]}..., this checkout has "
                f"{asset.sha256[:12]}...); re-export it from this checkout"
            )
    if int(_meta(reg, "num_vertices")) != asset.num_vertices:
        raise ModelError(
            f"{reg.path}: {_meta(reg, 'num_vertices')} vertices, the asset has {asset.num_vertices}"
        )
    crop = int(_meta(reg, "crop_size"))
    texture = int(_meta(com, "texture_size"))
    if int(_meta(reg, "texture_size")) != texture:
        raise ModelError(
            f"texture size: regressor metadata {_meta(reg, 'texture_size')}, completer {texture}"
        )
    kp_sess, kp_file = None, None
    kp_path = model_dir / KEYPOINT_REGRESSOR_FILE
    if kp_path.is_file():  # optional: without it the fit starts from the landmarks alone
        kp_sess = onnx_session(kp_path, threads, cache_dir=cache_dir, traffic=spins)
        kp_file = model_file(kp_path, kp_sess)
        if _meta(kp_file, "asset_sha256") != asset.sha256:
            raise ModelError(
                f"{kp_path} was exported for a different hand asset; re-export "
                "it from this checkout (python -m export keypoint-regressor)"
            )
        lacking = sorted(set(KEYPOINT_OUTPUTS) - set(kp_file.outputs))
        if lacking:
            raise ModelError(f"{kp_path}: no {', '.join(lacking)} outputs; re-export it")
    parts = load_completer_parts(com, threads, cache_dir, spins)
    if parts is None:
        com_sess = with_spinning_twin(
            com_sess, paths[COMPLETER_FILE], threads, None, cache_dir, spins
        )
    models = Models(
        regressor_session=reg_sess,
        completer_session=com_sess,
        regressor_file=reg,
        completer_file=com,
        asset=asset,
        crop_size=crop,
        focal_length=float(_meta(reg, "focal_length")),
        texture_size=texture,
        threads=threads,
        frontend=load_frontend(
            frontend_dir or default_frontend_dir(model_dir), threads, cache_dir, split_crops, spins
        ),
        keypoint_session=kp_sess,
        keypoint_file=kp_file,
        completer_parts=parts,
        **completer_feeding(com),
        traffic=traffic,
        spinning=spinning,
    )
    if pose:
        models.frontend.pose = load_pose_models(
            frontend_dir or default_frontend_dir(model_dir), threads, cache_dir, spins
        )
    log.info(
        "loaded %s and %s (asset %s, crop %d, texture %d)",
        reg.path,
        com.path,
        asset_name,
        crop,
        texture,
    )
    return models


def load_completer_parts(
    completer: ModelFile,
    threads: int | None = None,
    cache_dir: Path | None = None,
    traffic: Traffic | None = None,
) -> CompleterParts | None:
    """The parts of the `completer` graph beside it (`handtex.onnx_format.COMPLETER_PARTS`),
    or None: when there are none (a completer without fills, or one exported before them),
    and, with a warning, when they are incomplete or were cut from another file than this
    one (the whole graph is then served alone, as correct and slower).

    The first part's session never spins: while it runs, the fills are computed on a helper
    thread, and pool threads spinning between its parallel sections would take that thread's
    core (bench/results/completer_parts.md: 29.7 ms p50 with a quiet first part, 33.8
    spinning, scratch timings).
    The second part spins like every other graph (`onnx_session`'s `traffic`)."""
    paths = {
        part: completer.path.with_name(completer_part_name(completer.path.name, part))
        for part in COMPLETER_PARTS
    }
    present = [p for p in paths.values() if p.is_file()]
    if not present:
        return None
    hint = "re-export the completer (python -m export completer) to write both parts anew"
    if len(present) < len(paths):
        log.warning("%s: only %s of its parts; serving it whole; %s", completer.path, present, hint)
        return None
    sessions, files = {}, {}
    for part, path in paths.items():
        sessions[part] = onnx_session(
            path, threads, cache_dir=cache_dir, traffic=None if part == "samples" else traffic
        )
        files[part] = model_file(path, sessions[part])
        meta = files[part].metadata
        if (
            meta.get("handtex.model") != COMPLETER_PART_MODEL
            or meta.get(PART_KEY) != part
            or meta.get(WHOLE_SHA256_KEY) != completer.sha256
        ):
            log.warning(
                "%s is not the %s part of this %s (sha256 %s...); serving it whole; %s",
                path,
                part,
                completer.path.name,
                completer.sha256[:12],
                hint,
            )
            return None
    if set(files["fills"].inputs) - set(files["samples"].outputs) - set(completer.inputs):
        log.warning(
            "%s reads what neither its first part nor the samples give; %s", paths["fills"], hint
        )
        return None
    return CompleterParts(sessions["samples"], sessions["fills"], files["samples"], files["fills"])
