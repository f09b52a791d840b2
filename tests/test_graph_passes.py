"""The completer graph's rewrites (export.graph_passes): the softmax NaN guards gone and the
convolutions' channels padded, the output unchanged."""

import numpy as np
import pytest
import torch

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from export.graph_passes import drop_softmax_nan_guards, pad_conv_channels  # noqa: E402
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


def _conv_model(channels: list[int], group: int = 1):
    """x (2, C0, 9, 9) -> a chain of 3 x 3 convs to each next channel count -> y."""
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(1)
    nodes, inits, name = [], [], "x"
    for i, (c_in, c_out) in enumerate(zip(channels, channels[1:], strict=False)):
        w = rng.normal(size=(c_out, c_in // group, 3, 3)) / np.sqrt(9 * c_in // group)
        w = w.astype(np.float32)  # unit-variance outputs
        inits += [
            numpy_helper.from_array(w, f"w{i}"),
            numpy_helper.from_array(w[:, 0, 0, 0], f"b{i}"),
        ]
        out = "y" if i == len(channels) - 2 else f"h{i}"
        nodes.append(
            helper.make_node("Conv", [name, f"w{i}", f"b{i}"], [out], pads=[1] * 4, group=group)
        )
        name = out
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["B", channels[0], 9, 9])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["B", channels[-1], 9, 9])
    return helper.make_model(
        helper.make_graph(nodes, "g", [x], [y], inits),
        opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
        ir_version=ONNX_IR_VERSION,
    )


def test_conv_channels_are_padded_to_a_multiple_of_8_with_the_same_output():
    import onnxruntime as ort

    def run(model, x):
        sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
        return sess.run(None, {"x": x})[0]

    model = _conv_model([38, 16, 29, 3])  # 38 and 29 are padded; 16 and 3 stay
    x = np.random.default_rng(2).normal(size=(2, 38, 9, 9)).astype(np.float32)
    want = run(model, x)
    assert pad_conv_channels(model) == 2
    onnx.checker.check_model(model)
    widths = [
        onnx.numpy_helper.to_array(i).shape[1] for i in model.graph.initializer if i.name[0] == "w"
    ]
    assert widths == [40, 16, 32]
    assert [n.op_type for n in model.graph.node] == ["Pad", "Conv", "Conv", "Pad", "Conv"]
    # the same sums, in another order: float32 round-off only
    np.testing.assert_allclose(run(model, x), want, rtol=0, atol=2e-5)
    # grouped convs and narrow inputs are left alone
    assert pad_conv_channels(_conv_model([12, 12], group=3)) == 0
    assert pad_conv_channels(_conv_model([5, 16])) == 0
    # a weight two convs read is left as it is (padding it would break the other)
    shared = _conv_model([12, 12, 12])
    second = shared.graph.node[1]
    second.input[1] = shared.graph.node[0].input[1]
    assert pad_conv_channels(shared) == 0
