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
