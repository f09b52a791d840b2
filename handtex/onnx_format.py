"""The ONNX format of every graph HandTex writes (one opset, one IR version), and the image
regressor's input and output names, stated here once.

`onnx.helper.make_model` stamps the installed onnx release's newest opset unless told
otherwise (onnx 1.24.0: opset 29, which onnxruntime 1.32 refuses), so a graph built without
naming these changes with the onnx release that happens to be installed. The torch export
(`export.onnx_export`), the MediaPipe converter (`handtex.assets.tflite_onnx`) and every test
that builds a graph by hand take them from here (`tests/test_onnx_format.py` checks the last).
"""

# Opset 17 has every operator our graphs use (LayerNormalization among them), and every
# onnxruntime release since 1.14 runs it.
ONNX_OPSET = 17
# IR 8 is the oldest that carries opset 17: the widest range of onnxruntime versions loads it.
ONNX_IR_VERSION = 8

# The image regressor's graph (`regressor.onnx`): what the export writes (training.models,
# export) and the runtime reads (handtex.runtime.models), stated once for both sides.
REGRESSOR_INPUT_NAME = "image"
REGRESSOR_OUTPUT_NAMES = (
    "vertices",
    "joints",
    "keypoints_2d",
    "cam",
    "global_orient",
    "hand_pose",
    "betas",
)

# The texture completer's two parts beside `texture_completer.onnx` (`export.graph_split`): the
# first reads only the samples (uv, rgb, valid), the second its outputs and the classical
# fills, so the fills are computed while the first runs (`handtex.runtime.models`). Each part
# names the whole graph it was cut from by that file's sha256, so a whole graph exported again
# without its parts is never served with stale ones.
COMPLETER_PARTS = ("samples", "fills")
COMPLETER_PART_MODEL = "texture_completer_part"  # their `handtex.model`
PART_KEY = "handtex.part"  # which part: one of COMPLETER_PARTS
WHOLE_SHA256_KEY = "handtex.whole_sha256"  # the sha256 of the graph file they were cut from


def completer_part_name(completer_file: str, part: str) -> str:
    """The file name of `part` (one of COMPLETER_PARTS) of the completer graph file
    `completer_file` ("texture_completer.onnx" -> "texture_completer.samples_part.onnx")."""
    if part not in COMPLETER_PARTS:
        raise ValueError(f"part must be one of {COMPLETER_PARTS}, got {part!r}")
    stem = completer_file.removesuffix(".onnx")
    return f"{stem}.{part}_part.onnx"


# How the service feeds a completer graph's transformer (`handtex.completer_inputs
# .merge_samples`): its samples merged per texel of this layout side, a string integer; absent
# or "0": every sample its own token. A property of the exported graph, chosen by measurement
# for the weights it carries (`python -m export completer --token-side S`), so a graph that
# was never measured that way is fed as it was trained.
TOKEN_SIDE_KEY = "handtex.token_side"

# The completer graph's `CompleterConfig` as JSON (`export.onnx_export.completer_metadata`),
# where a graph also names its surface fill's steps (`handtex.surface_fill.SurfaceSteps`).
COMPLETER_CONFIG_KEY = "handtex.completer_config"
