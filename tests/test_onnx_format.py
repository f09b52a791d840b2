"""Every graph the project builds names its opset: a new onnx release must not change it."""

import ast
from pathlib import Path

import numpy as np
import pytest

from handtex.onnx_format import ONNX_IR_VERSION, ONNX_OPSET

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted(
    p
    for folder in ("handtex", "training", "export", "service", "bench", "tests")
    for p in (ROOT / folder).rglob("*.py")
)


def make_model_calls(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name in ("make_model", "make_model_gen_version"):
                yield node


def test_every_hand_built_graph_names_its_opset_and_ir_version():
    unnamed = []
    for path in SOURCES:
        for call in make_model_calls(ast.parse(path.read_text(), str(path))):
            keywords = {k.arg for k in call.keywords}
            if not {"opset_imports", "ir_version"} <= keywords:
                unnamed.append(f"{path.relative_to(ROOT)}:{call.lineno}")
    assert not unnamed, (
        "onnx.helper.make_model without opset_imports= and ir_version= (take them from "
        f"handtex.onnx_format): {unnamed}"
    )


def test_the_scan_sees_an_unnamed_call():
    calls = list(make_model_calls(ast.parse("from onnx import helper\nhelper.make_model(g)\n")))
    assert len(calls) == 1 and not calls[0].keywords


def test_the_opset_is_one_that_onnxruntime_runs():
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [2])
    graph = helper.make_graph(
        [helper.make_node("Relu", ["x"], ["y"])],
        "g",
        [x],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [2])],
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET)], ir_version=ONNX_IR_VERSION
    )
    onnx.checker.check_model(model)
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    assert sess.run(None, {"x": np.array([-1.0, 2.0], "float32")})[0].tolist() == [
        0.0,
        2.0,
    ]
