"""ONNX export of the regressor and the texture completer (ARCHITECTURE.md section 7).

Exporter: `torch.onnx.export(..., dynamo=False)`, the TorchScript-based exporter (the
dynamo exporter needs `onnxscript`, which is not a dependency). Opset `DEFAULT_OPSET`.

`regressor.onnx`
    input  `image` uint8 (B, 256, 256, 3) RGB crop; normalisation is inside the graph.
    outputs `vertices` (B, V, 3), `joints` (B, 21, 3), `keypoints_2d` (B, 21, 2) crop pixels,
    `cam` (B, 3) weak perspective (s, tx, ty), `global_orient` (B, 1, 3, 3),
    `hand_pose` (B, 15, 3, 3), `betas` (B, 10). The hand layer is inside the graph.
    `vertices` and `joints` are in the crop camera's axes (x right, y down, z forward) but
    *not* translated: add `cam_t = (tx, ty, 2 f / (crop_size s))` to place them in the
    crop camera (`handtex.camera.weak_perspective_to_translation`); the metadata says so.

`texture_completer.onnx`
    inputs `uv` float32 (B, L, 2) in [0, 1]^2, `rgb` float32 (B, L, 3) in [0, 1],
    `valid` bool (B, L) (False = padding, ignored); output `texture` float32
    (B, 3, 224, 224) in [0, 1]. L >= 1 (an empty sample set is not part of the graph).
    A residual completer also takes its classical fills (`handtex.completer_inputs`), and is
    also written as two parts beside it (`write_completer_parts`): one that reads only the
    samples and one that reads its outputs and the fills, so that the service computes the
    fills while the first part runs.

Both graphs have a dynamic batch axis `B` (and `L` for the completer), pass
`onnx.checker`, and carry metadata properties (`metadata_props`, all strings; lists and
dicts as JSON) that the service reads to configure itself: see `regressor_metadata` and
`completer_metadata`. Graphs over 2 GB (the `hamer-h` preset) are saved with their weights
as external data in `<name>.onnx.data` next to the graph.
"""

from __future__ import annotations

import json
import logging
import subprocess
import tempfile
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from handtex.camera import CROP_SIZE, FOCAL_LENGTH, IMAGENET_MEAN, IMAGENET_STD
from handtex.onnx_format import (
    COMPLETER_CONFIG_KEY,
    COMPLETER_PART_MODEL,
    COMPLETER_PARTS,
    ONNX_OPSET,
    PART_KEY,
    TOKEN_SIDE_KEY,
    WHOLE_SHA256_KEY,
    completer_part_name,
)

log = logging.getLogger(__name__)

DEFAULT_OPSET = ONNX_OPSET  # the one opset of the project (handtex.onnx_format)
REGRESSOR_FILE = "regressor.onnx"
COMPLETER_FILE = "texture_completer.onnx"
COMPLETER_OUTPUT_NAMES = ("texture",)
# protobuf's hard limit is 2 GiB; leave room for the graph itself.
EXTERNAL_DATA_THRESHOLD = 1_800_000_000
VERTEX_FRAME = (
    "vertices and joints: hand model frame with the crop camera's axes (x right, y down, "
    "z forward), not translated; add cam_t = (tx, ty, 2 * focal_length / (crop_size * s)) "
    "from cam = (s, tx, ty) to place them in the crop camera"
)


def git_commit(cwd: str | Path | None = None) -> str | None:
    """`git rev-parse HEAD` of the working tree (None outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=cwd or Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def provenance(
    checkpoint: str | Path | None = None,
    config: dict | None = None,
    metrics: dict | None = None,
    step: int | None = None,
) -> dict[str, Any]:
    """Training provenance for the metadata: checkpoint path, step, config, git commit,
    metrics (each None when unknown) and the torch version that exported."""
    return {
        "checkpoint": str(checkpoint) if checkpoint is not None else None,
        "step": step,
        "config": config,
        "commit": git_commit(),
        "metrics": metrics,
        "torch": torch.__version__,
    }


def _common_metadata(prov: dict | None) -> dict[str, str]:
    return {
        "handtex.opset": str(DEFAULT_OPSET),
        "handtex.provenance": json.dumps(prov or provenance(), sort_keys=True, default=str),
    }


def regressor_metadata(asset, prov: dict | None = None) -> dict[str, str]:
    """Metadata properties of `regressor.onnx` (all values strings).

    Args:
        asset: the `HandAsset` the regressor's hand layer was built from.
        prov: `provenance(...)` (a fresh one without checkpoint/config/metrics if None).
    """
    from training.texture.completer import TEXTURE_SIZE

    meta = {
        "handtex.model": "regressor",
        "handtex.input": "image uint8 (B, 256, 256, 3) RGB crop, normalisation inside",
        "handtex.outputs": json.dumps(list(_regressor_output_names())),
        "handtex.crop_size": str(CROP_SIZE),
        "handtex.focal_length": repr(float(FOCAL_LENGTH)),
        "handtex.imagenet_mean": json.dumps(list(IMAGENET_MEAN)),
        "handtex.imagenet_std": json.dumps(list(IMAGENET_STD)),
        "handtex.asset_name": asset.name,
        "handtex.asset_sha256": asset.sha256,
        "handtex.num_vertices": str(int(asset.vertices.shape[0])),
        "handtex.texture_size": str(TEXTURE_SIZE),
        "handtex.vertex_frame": VERTEX_FRAME,
        "handtex.units": "metres",
    }
    return {**meta, **_common_metadata(prov)}


def completer_metadata(config, asset=None, prov: dict | None = None) -> dict[str, str]:
    """Metadata properties of `texture_completer.onnx` (all values strings).

    Args:
        config: the model's `CompleterConfig`.
        asset: the `HandAsset` whose UV layout the textures use (the default asset if None).
        prov: `provenance(...)`.
    """
    from handtex.assets.format import load_asset
    from training.config import to_dict
    from training.texture.completer import TEXTURE_SIZE

    asset = load_asset() if asset is None else asset
    meta = {
        "handtex.model": "texture_completer",
        "handtex.inputs": "uv float32 (B, L, 2) in [0,1] (u right, v up), rgb float32 "
        "(B, L, 3) in [0,1], valid bool (B, L) (False = padding)",
        "handtex.output": "texture float32 (B, 3, 224, 224) in [0,1], row = (1 - v) H",
        "handtex.texture_size": str(TEXTURE_SIZE),
        "handtex.asset_name": asset.name,
        "handtex.asset_sha256": asset.sha256,
        "handtex.crop_size": str(CROP_SIZE),
        "handtex.focal_length": repr(float(FOCAL_LENGTH)),
        "handtex.imagenet_mean": json.dumps(list(IMAGENET_MEAN)),
        "handtex.imagenet_std": json.dumps(list(IMAGENET_STD)),
        COMPLETER_CONFIG_KEY: json.dumps(to_dict(config), sort_keys=True),
    }
    return {**meta, **_common_metadata(prov)}


def read_metadata(path: str | Path) -> dict[str, str]:
    """The `metadata_props` of an ONNX file (without loading external weights)."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return {p.key: p.value for p in model.metadata_props}


def _regressor_output_names() -> tuple[str, ...]:
    from training.models.regressor import ONNX_OUTPUT_NAMES

    return ONNX_OUTPUT_NAMES


def _parameter_bytes(model: nn.Module) -> int:
    tensors = list(model.parameters()) + list(model.buffers())
    return sum(t.numel() * t.element_size() for t in tensors)


def _trace_export(module, args, raw, input_names, output_names, dynamic_axes, opset) -> None:
    """`torch.onnx.export` with the TorchScript exporter (`dynamo=False`) to `raw`."""
    with torch.no_grad(), warnings.catch_warnings():
        # Tracer warnings about Python ints from shapes are expected: B and L are dynamic
        # axes and those ints feed only reshape/expand sizes (checked by the parity tests).
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message=".*dynamo=False.*")
        torch.onnx.export(
            module,
            args,
            str(raw),
            input_names=list(input_names),
            output_names=list(output_names),
            dynamic_axes=dynamic_axes,
            opset_version=opset,
            do_constant_folding=True,
            dynamo=False,
        )


def _export(
    module: nn.Module,
    args: tuple[torch.Tensor, ...],
    path: Path,
    input_names: tuple[str, ...],
    output_names: tuple[str, ...],
    dynamic_axes: dict[str, dict[int, str]],
    metadata: dict[str, str],
    opset: int,
    output_shapes: dict[str, list[int | str]] | None = None,
    graph_pass=None,
) -> Path:
    """Trace-export `module` to `path`, add `metadata`, declare `output_shapes` (the tracer
    leaves some static sizes symbolic), apply `graph_pass(model)` if given, save (external
    data if large), run `onnx.checker`. Returns `path`."""
    import onnx

    if opset < 17:
        raise ValueError(f"opset must be >= 17, got {opset}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    large = _parameter_bytes(module) > EXTERNAL_DATA_THRESHOLD
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        raw = Path(tmp) / path.name
        fastpath = torch.backends.mha.get_fastpath_enabled()
        # nn.MultiheadAttention's eval fast path (aten::_native_multi_head_attention) has no
        # ONNX symbolic; the regular path exports as MatMul/Softmax and computes the same.
        torch.backends.mha.set_fastpath_enabled(False)
        try:
            _trace_export(module, args, raw, input_names, output_names, dynamic_axes, opset)
        finally:
            torch.backends.mha.set_fastpath_enabled(fastpath)
        model = onnx.load(str(raw))  # pulls in external data if the exporter wrote any
        if graph_pass is not None:
            log.info("%s: %s rewrote %d nodes", path.name, graph_pass.__name__, graph_pass(model))
        del model.metadata_props[:]
        for key, value in metadata.items():
            model.metadata_props.add(key=key, value=value)
        for out in model.graph.output:
            for dim, size in zip(
                out.type.tensor_type.shape.dim,
                (output_shapes or {}).get(out.name, []),
                strict=False,
            ):
                if isinstance(size, int):
                    dim.dim_value = size
                else:
                    dim.dim_param = size
        for stale in (path, path.with_name(path.name + ".data")):
            stale.unlink(missing_ok=True)
        if large:
            onnx.save_model(
                model,
                str(path),
                save_as_external_data=True,
                all_tensors_to_one_file=True,
                location=path.name + ".data",
            )
        else:
            onnx.save_model(model, str(path))
    onnx.checker.check_model(str(path), full_check=True)
    log.info("wrote %s (opset %d%s)", path, opset, ", external data" if large else "")
    return path


def export_regressor(
    model: nn.Module,
    path: str | Path,
    asset=None,
    prov: dict | None = None,
    opset: int = DEFAULT_OPSET,
) -> Path:
    """Export a `Regressor` to `path` (`regressor.onnx`, the module docstring's contract).

    Args:
        model: a `training.models.Regressor` (put in eval mode here).
        path: the .onnx file to write.
        asset: its `HandAsset` for the metadata (the default asset if None; must be the
            one the model's hand layer was built from).
        prov: `provenance(...)` for the metadata.
        opset: ONNX opset (>= 17).
    """
    from handtex.assets.format import load_asset
    from training.models.regressor import ONNX_INPUT_NAME, ONNX_OUTPUT_NAMES, ExportableRegressor

    asset = load_asset() if asset is None else asset
    wrapped = ExportableRegressor(model.eval()).eval()
    dummy = torch.randint(0, 256, (2, CROP_SIZE, CROP_SIZE, 3), dtype=torch.uint8)
    axes = {ONNX_INPUT_NAME: {0: "B"}, **{name: {0: "B"} for name in ONNX_OUTPUT_NAMES}}
    return _export(
        wrapped,
        (dummy,),
        Path(path),
        (ONNX_INPUT_NAME,),
        ONNX_OUTPUT_NAMES,
        axes,
        regressor_metadata(asset, prov),
        opset,
    )


def export_completer(
    model: nn.Module,
    path: str | Path,
    asset=None,
    prov: dict | None = None,
    opset: int = DEFAULT_OPSET,
    token_side: int = 0,
) -> Path:
    """Export a `TextureCompleter` to `path` (`texture_completer.onnx`); `token_side`: how
    the service feeds its transformer (`handtex.onnx_format.TOKEN_SIDE_KEY`; 0: every sample
    its own token, as it was trained; choose another by measuring it, `bench texture-real
    --token-sides`).

    Args:
        model: a `training.texture.completer.TextureCompleter` (put in eval mode here).
        path: the .onnx file to write.
        asset: the `HandAsset` whose UV layout it completes (metadata only; default asset).
        prov: `provenance(...)` for the metadata.
        opset: ONNX opset (>= 17).
    """
    from export.graph_passes import completer_graph_passes
    from training.texture.completer import TEXTURE_SIZE

    model = model.eval()
    g = torch.Generator().manual_seed(0)
    b, length = 2, 16  # L > 1 so the tracer cannot specialise the sample axis to 1
    uv, rgb = torch.rand(b, length, 2, generator=g), torch.rand(b, length, 3, generator=g)
    valid = torch.ones(b, length, dtype=torch.bool)
    valid[1, length // 2 :] = False
    axes = {
        "uv": {0: "B", 1: "L"},
        "rgb": {0: "B", 1: "L"},
        "valid": {0: "B", 1: "L"},
        "texture": {0: "B"},
    }
    # a residual completer's classical fills are inputs after the samples
    from handtex.completer_inputs import SAMPLE_INPUTS, completer_feed
    from handtex.surface_fill import default_surface_graph

    names = model.input_names
    feed = completer_feed(
        names,
        uv.numpy(),
        rgb.numpy(),
        valid.numpy(),
        TEXTURE_SIZE,
        lambda: default_surface_graph(model.config.surface_size),
        model.surface_steps,
    )
    inputs = tuple(torch.from_numpy(feed[n]) for n in names)
    for n in names[len(SAMPLE_INPUTS) :]:
        axes[n] = {0: "B"}
    path = _export(
        model,
        inputs,
        Path(path),
        names,
        COMPLETER_OUTPUT_NAMES,
        axes,
        {**completer_metadata(model.config, asset, prov), TOKEN_SIDE_KEY: str(int(token_side))},
        opset,
        {"texture": ["B", 3, TEXTURE_SIZE, TEXTURE_SIZE]},
        completer_graph_passes,
    )
    fills = names[len(SAMPLE_INPUTS) :]
    if fills:  # a residual completer: its fills can be computed while its first part runs
        write_completer_parts(path, fills)
    else:  # parts of an earlier export would name another file: none is served, and none kept
        for stale in completer_part_paths(path).values():
            stale.unlink(missing_ok=True)
    return path


def completer_part_paths(path: str | Path) -> dict[str, Path]:
    """The part files of the completer graph `path`, by part (`handtex.onnx_format`)."""
    path = Path(path)
    return {part: path.with_name(completer_part_name(path.name, part)) for part in COMPLETER_PARTS}


def write_completer_parts(
    path: str | Path, fills: tuple[str, ...] | None = None
) -> dict[str, Path]:
    """Cut the completer graph at `path` before the nodes that read its `fills` inputs
    (default: its inputs after the samples; `export.graph_split.split_at_inputs`) and save
    both parts beside it, each naming the whole file by its sha256
    (`handtex.onnx_format.WHOLE_SHA256_KEY`); the part paths. The graph file itself is not
    changed, so the committed one can be given its parts as it is."""
    import onnx

    from export.graph_split import split_at_inputs
    from handtex.completer_inputs import SAMPLE_INPUTS
    from handtex.files import file_sha256

    path = Path(path)
    whole = file_sha256(path)
    model = onnx.load(str(path))
    if fills is None:
        fills = tuple(i.name for i in model.graph.input if i.name not in SAMPLE_INPUTS)
    parts = dict(zip(COMPLETER_PARTS, split_at_inputs(model, fills), strict=True))
    paths = completer_part_paths(path)
    for part, graph in parts.items():
        meta = {p.key: p.value for p in graph.metadata_props}
        meta["handtex.model"] = COMPLETER_PART_MODEL
        meta[PART_KEY], meta[WHOLE_SHA256_KEY] = part, whole
        del graph.metadata_props[:]
        for key, value in meta.items():
            graph.metadata_props.add(key=key, value=value)
        onnx.save_model(graph, str(paths[part]))
        onnx.checker.check_model(str(paths[part]), full_check=True)
        log.info("wrote %s (the %s part of %s)", paths[part], part, path.name)
    return paths
