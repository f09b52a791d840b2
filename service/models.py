"""The two ONNX models in onnxruntime, configured from their own metadata (export/onnx_export.py).

`load_models(model_dir)` opens `regressor.onnx` and `texture_completer.onnx`, reads their
`handtex.*` metadata properties (crop size, focal length, texture size, hand asset name and
hash), loads that hand asset and refuses to serve if the asset's hash or vertex count differ
from what the regressor was exported with (the mesh would be garbage). Sessions are CPU,
`ORT_ENABLE_ALL`, `threads` intra-op threads; `InferenceSession.run` is thread-safe, so one
`Models` serves concurrent requests. `warm_up()` runs each graph once so the first request
does not pay for onnxruntime's lazy initialisation.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handtex.assets import HandAsset, load_asset
from handtex.files import file_sha256

log = logging.getLogger(__name__)

REGRESSOR_FILE = "regressor.onnx"
COMPLETER_FILE = "texture_completer.onnx"
REGRESSOR_OUTPUTS = (
    "vertices", "joints", "keypoints_2d", "cam", "global_orient", "hand_pose", "betas",
)  # fmt: skip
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
            "file": self.path.name, "size_bytes": self.size_bytes, "sha256": self.sha256,
            "inputs": self.inputs, "outputs": self.outputs, "metadata": meta,
        }  # fmt: skip



def _session(path: Path, threads: int | None):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3  # unused-initializer notices are the exporter's, not ours
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as err:  # noqa: BLE001 - onnxruntime raises its own exception types
        raise ModelError(f"{path}: onnxruntime cannot load it ({err}); {EXPORT_HINT}") from err


def _describe(path: Path, sess) -> ModelFile:
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    return ModelFile(
        path=path, size_bytes=path.stat().st_size, sha256=file_sha256(path), metadata=meta,
        inputs={i.name: list(i.shape) for i in sess.get_inputs()},
        outputs={o.name: list(o.shape) for o in sess.get_outputs()},
    )  # fmt: skip


def _meta(file: ModelFile, key: str) -> str:
    try:
        return file.metadata[f"handtex.{key}"]
    except KeyError as err:
        raise ModelError(
            f"{file.path}: metadata property handtex.{key} is missing; it was not written by "
            f"`python -m export`, {EXPORT_HINT}"
        ) from err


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
    warmup_ms: dict[str, float] = field(default_factory=dict)

    def regress(self, crops: np.ndarray) -> dict[str, np.ndarray]:
        """(B, crop, crop, 3) uint8 RGB crops -> the regressor's outputs by name (float64)."""
        outs = self.regressor_session.run(list(REGRESSOR_OUTPUTS), {"image": crops})
        return {n: o.astype(np.float64) for n, o in zip(REGRESSOR_OUTPUTS, outs, strict=True)}

    def complete(self, uv: np.ndarray, rgb: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """uv (B, L, 2), rgb (B, L, 3) in [0, 1], valid (B, L) -> textures (B, 3, T, T)."""
        feed = {
            "uv": np.ascontiguousarray(uv, np.float32),
            "rgb": np.ascontiguousarray(rgb, np.float32),
            "valid": np.ascontiguousarray(valid, np.bool_),
        }
        (texture,) = self.completer_session.run(["texture"], feed)
        return texture

    def warm_up(self) -> dict[str, float]:
        """Run each graph once (onnxruntime allocates lazily); returns ms per model."""
        start = time.perf_counter()
        self.regress(np.zeros((1, self.crop_size, self.crop_size, 3), np.uint8))
        mid = time.perf_counter()
        self.complete(np.full((1, 64, 2), 0.5), np.full((1, 64, 3), 0.5), np.ones((1, 64), bool))
        end = time.perf_counter()
        self.warmup_ms = {"regressor": 1000 * (mid - start), "completer": 1000 * (end - mid)}
        return self.warmup_ms

    def describe(self) -> dict:
        """/v1/info's `models` section."""
        import onnxruntime as ort

        return {
            "regressor": self.regressor_file.describe(),
            "texture_completer": self.completer_file.describe(),
            "asset": {
                "name": self.asset.name, "sha256": self.asset.sha256,
                "num_vertices": self.asset.num_vertices, "num_faces": self.asset.num_faces,
                "num_uvs": int(len(self.asset.uvs)),
            },
            "crop_size": self.crop_size, "focal_length": self.focal_length,
            "texture_size": self.texture_size,
            "onnxruntime": ort.__version__, "threads": self.threads,
            "warmup_ms": {k: round(v, 1) for k, v in self.warmup_ms.items()},
        }  # fmt: skip


def load_models(model_dir: str | Path, threads: int | None = None) -> Models:
    """Open both graphs in `model_dir` and check that they fit together and fit the asset.

    Raises:
        ModelError: a file is missing, unreadable, lacks HandTex metadata, or the models
            disagree with each other or with the hand asset.
    """
    model_dir = Path(model_dir)
    paths = {name: model_dir / name for name in (REGRESSOR_FILE, COMPLETER_FILE)}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise ModelError(f"missing model file(s): {', '.join(missing)}; {EXPORT_HINT}")
    reg_sess = _session(paths[REGRESSOR_FILE], threads)
    com_sess = _session(paths[COMPLETER_FILE], threads)
    reg = _describe(paths[REGRESSOR_FILE], reg_sess)
    com = _describe(paths[COMPLETER_FILE], com_sess)
    for file, kind in ((reg, "regressor"), (com, "texture_completer")):
        if _meta(file, "model") != kind:
            raise ModelError(f"{file.path}: metadata says it is a {_meta(file, 'model')!r}, "
                             f"expected {kind!r}")  # fmt: skip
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
        raise ModelError(f"{reg.path}: {_meta(reg, 'num_vertices')} vertices, the asset has "
                         f"{asset.num_vertices}")  # fmt: skip
    crop = int(_meta(reg, "crop_size"))
    texture = int(_meta(com, "texture_size"))
    if int(_meta(reg, "texture_size")) != texture:
        raise ModelError(f"texture size: regressor metadata {_meta(reg, 'texture_size')}, "
                         f"completer {texture}")  # fmt: skip
    models = Models(
        regressor_session=reg_sess, completer_session=com_sess, regressor_file=reg,
        completer_file=com, asset=asset, crop_size=crop,
        focal_length=float(_meta(reg, "focal_length")), texture_size=texture, threads=threads,
    )  # fmt: skip
    log.info("loaded %s and %s (asset %s, crop %d, texture %d)", reg.path, com.path,
             asset_name, crop, texture)  # fmt: skip
    return models
