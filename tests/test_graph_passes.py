"""The softmax NaN-guard removal: guards gone from the completer graph, output unchanged."""

import numpy as np
import pytest
import torch

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from export.graph_passes import drop_softmax_nan_guards  # noqa: E402
from export.onnx_export import export_completer  # noqa: E402
from export.parity import completer_parity  # noqa: E402
from handtex.onnx_format import ONNX_IR_VERSION, ONNX_OPSET  # noqa: E402
from training.texture.completer import CompleterConfig, TextureCompleter  # noqa: E402


def test_completer_graph_has_no_nan_guards_and_keeps_parity(tmp_path):
    torch.manual_seed(0)
    model = TextureCompleter(CompleterConfig(layers=2)).eval()
    path = export_completer(model, tmp_path / "c.onnx")
    graph = onnx.load(str(path)).graph
    assert not [n for n in graph.node if n.op_type == "IsNaN"]
    used = {name for n in graph.node for name in n.input}
    assert all(i.name in used for i in graph.initializer)
    diffs = completer_parity(model, path)
    assert diffs["texture"] <= 1e-4 and diffs["padding"] <= 1e-4


def test_pass_removes_exactly_the_guard_pattern():
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [2, 3])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [2, 3])
    zero = helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])
    nodes = [
        helper.make_node("Softmax", ["x"], ["p"], axis=-1),
        helper.make_node("IsNaN", ["p"], ["nan"]),
        helper.make_node("Where", ["nan", "zero", "p"], ["q"]),
        helper.make_node("Relu", ["q"], ["y"]),
    ]
    model = helper.make_model(
        helper.make_graph(nodes, "g", [x], [y], [zero]),
        opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
        ir_version=ONNX_IR_VERSION,
    )
    assert drop_softmax_nan_guards(model) == 1
    assert [n.op_type for n in model.graph.node] == ["Softmax", "Relu"]
    assert list(model.graph.node[1].input) == ["p"]
    assert not model.graph.initializer
    onnx.checker.check_model(model)
    import onnxruntime as ort

    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    inp = np.random.default_rng(0).normal(size=(2, 3)).astype(np.float32)
    e = np.exp(inp - inp.max(-1, keepdims=True))
    np.testing.assert_allclose(
        sess.run(None, {"x": inp})[0], e / e.sum(-1, keepdims=True), rtol=1e-6
    )
