"""The ONNX format of every graph HandTex writes: one opset and one IR version, stated here.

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
