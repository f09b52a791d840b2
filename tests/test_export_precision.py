"""fp16 / int8 variants of tiny exported graphs: they load, keep the contract's I/O types
and metadata, and stay close to fp32; the fp16 re-sort emits each node once; the CLI
writes both variants with their deltas."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

from export.onnx_export import export_completer, export_regressor, read_metadata  # noqa: E402
from export.parity import padded_samples, random_crops, session  # noqa: E402
from export.precision import _toposort, completer_delta, convert, regressor_delta  # noqa: E402

# Bounds against fp32 with some headroom over what these random-weight tiny models give
# (fp16: texture L1 ~0.001 / max ~0.005 in 0-255 units, vertices ~0.1 mm mean / ~0.4 mm
# max, keypoints ~0.3 px; int8: texture ~0.013 / ~0.1, vertices ~1 mm / ~4.4 mm). The
# committed completer gives fp16 0.54 / 2.0 and int8 5.8 / 31 (texture L1 / max).
COMPLETER_BOUNDS = {"fp16": (0.02, 0.2), "int8": (0.25, 2.5)}  # L1, max (0-255)
REGRESSOR_BOUNDS = {"fp16": (5e-4, 1e-3, 2.0), "int8": (3e-3, 1e-2, 20.0)}  # m, m, px


@pytest.fixture(scope="module")
def tiny_completer(tmp_path_factory):
    import torch

    from training.texture.completer import CompleterConfig, TextureCompleter

    torch.manual_seed(0)
    model = TextureCompleter(CompleterConfig(layers=2)).eval()
    return export_completer(model, tmp_path_factory.mktemp("prec") / "texture_completer.onnx")


@pytest.fixture(scope="module")
def tiny_regressor(tmp_path_factory):
    import torch

    from export.onnx_export import provenance
    from handtex.assets.format import load_asset
    from training.models import Regressor

    torch.manual_seed(0)
    model = Regressor("tiny").eval()
    prov = provenance("tiny.pt", {"preset": "tiny"}, None, 0)
    path = tmp_path_factory.mktemp("prec") / "regressor.onnx"
    return export_regressor(model, path, load_asset(), prov)


def _float_initializers(path) -> set[str]:
    """Data type names of the graph's floating-point initializers."""
    names = {onnx.TensorProto.FLOAT: "float32", onnx.TensorProto.FLOAT16: "float16"}
    return {
        names[t.data_type] for t in onnx.load(str(path)).graph.initializer if t.data_type in names
    }


def _single_assignment(path) -> None:
    graph = onnx.load(str(path)).graph
    outputs = [o for n in graph.node for o in n.output if o]
    assert len(outputs) == len(set(outputs))


@pytest.mark.parametrize("precision", ["fp16", "int8"])
def test_completer_variant(tiny_completer, precision):
    out = convert(tiny_completer, tiny_completer.with_name(f"c.{precision}.onnx"), precision)
    meta = read_metadata(out)
    assert meta["handtex.precision"] == precision
    assert meta["handtex.model"] == "texture_completer"
    _single_assignment(out)
    if precision == "fp16":
        assert _float_initializers(out) == {"float16"}
    uv, rgb, valid, _ = padded_samples(2, 37)
    tex = session(out).run(None, {"uv": uv, "rgb": rgb, "valid": valid})[0]
    assert tex.dtype == np.float32 and tex.shape == (2, 3, 224, 224)
    l1, worst = COMPLETER_BOUNDS[precision]
    for length in (37, 1000):
        delta = completer_delta(tiny_completer, out, length=length)
        assert delta["texture_l1_255"] < l1 and delta["texture_max_255"] < worst, delta


@pytest.mark.parametrize("precision", ["fp16", "int8"])
def test_regressor_variant(tiny_regressor, precision):
    from training.models import ONNX_OUTPUT_NAMES

    out = convert(tiny_regressor, tiny_regressor.with_name(f"r.{precision}.onnx"), precision)
    meta = read_metadata(out)
    assert meta["handtex.precision"] == precision
    assert meta["handtex.model"] == "regressor"
    _single_assignment(out)
    if precision == "fp16":
        assert _float_initializers(out) == {"float16"}
    outs = session(out).run(None, {"image": random_crops(3)})
    ref = session(tiny_regressor).run(None, {"image": random_crops(3)})
    assert [o.dtype for o in outs] == [np.float32] * len(ONNX_OUTPUT_NAMES)
    assert [o.shape for o in outs] == [r.shape for r in ref]
    mean, worst, px = REGRESSOR_BOUNDS[precision]
    delta = regressor_delta(tiny_regressor, out, batch=3, seed=1)
    assert delta["vertex_mean_m"] < mean and delta["vertex_max_m"] < worst, delta
    assert delta["keypoints_2d_max_px"] < px, delta


def test_toposort_emits_each_node_once():
    """A node made ready earlier in the same pass is emitted then, and only then (the old
    sort also carried it to the next pass: the fp16 graph's duplicate Mod outputs)."""
    from onnx import TensorProto, helper

    nodes = [
        helper.make_node("Relu", ["b"], ["c"], name="C"),  # needs B's output
        helper.make_node("Relu", ["x"], ["a"], name="A"),
        helper.make_node("Relu", ["a"], ["b"], name="B"),
    ]  # ready once A ran
    graph = helper.make_graph(
        nodes,
        "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("c", TensorProto.FLOAT, [1])],
    )
    _toposort(graph)
    assert [n.name for n in graph.node] == ["A", "B", "C"]
    bad = helper.make_graph(
        [helper.make_node("Relu", ["missing"], ["y"])],
        "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])],
    )
    with pytest.raises(ValueError):
        _toposort(bad)


def test_cli_writes_variants(tmp_path, capsys):
    import torch

    from export.__main__ import main
    from training.models import Regressor
    from training.regressor_loop import save_regressor
    from training.stages.warmup import save_completer
    from training.texture.completer import CompleterConfig, TextureCompleter

    torch.manual_seed(1)
    reg_ckpt, comp_ckpt = tmp_path / "regressor.pt", tmp_path / "completer.pt"
    save_regressor(reg_ckpt, Regressor("tiny"), "anny_right", 5, {"preset": "tiny"})
    save_completer(comp_ckpt, TextureCompleter(CompleterConfig(layers=2)), 7, {"x": 1})
    out = tmp_path / "out"
    rc = main(
        [
            "all",
            "--regressor-checkpoint",
            str(reg_ckpt),
            "--completer-checkpoint",
            str(comp_ckpt),
            "--out",
            str(out),
            "--precision",
            "fp16",
            "int8",
            "--quiet",
        ]
    )
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    for row in rows:
        assert [v["precision"] for v in row["variants"]] == ["fp16", "int8"]
        for v in row["variants"]:
            assert read_metadata(v["path"])["handtex.precision"] == v["precision"]
            delta = v["accuracy_vs_fp32"]
            if row["model"] == "regressor":
                assert delta["vertex_max_m"] < REGRESSOR_BOUNDS[v["precision"]][1]
            else:
                assert delta["texture_l1_255"] < COMPLETER_BOUNDS[v["precision"]][0]


def test_bad_precision(tiny_completer):
    with pytest.raises(ValueError):
        convert(tiny_completer, tiny_completer.with_name("x.onnx"), "int4")
