"""The texture completer in two parts (export.graph_split, handtex.runtime.models): the cut,
the parts the export writes beside a residual completer, and the runtime that computes the
fills while the first part runs, falling back to the whole graph when the parts are missing
or stale."""

import logging
import shutil
import threading

import numpy as np
import pytest
import torch

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from _service_models import TINY_COMPLETER, tiny_model_dir  # noqa: E402

from export.graph_split import split_at_inputs  # noqa: E402
from export.onnx_export import (  # noqa: E402
    COMPLETER_FILE,
    completer_part_paths,
    export_completer,
    read_metadata,
)
from export.parity import ParityError, completer_parity  # noqa: E402
from handtex.files import file_sha256  # noqa: E402
from handtex.onnx_format import (  # noqa: E402
    COMPLETER_PART_MODEL,
    ONNX_IR_VERSION,
    ONNX_OPSET,
    PART_KEY,
    WHOLE_SHA256_KEY,
    completer_part_name,
)
from handtex.runtime.models import load_models  # noqa: E402
from handtex.runtime.pipeline import Pipeline  # noqa: E402
from training.texture.completer import CompleterConfig, TextureCompleter  # noqa: E402


def _run(model, feed):
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    outs = sess.run(None, {i.name: feed[i.name] for i in sess.get_inputs()})
    return dict(zip([o.name for o in sess.get_outputs()], outs, strict=True))


def _toy_graph():
    """y = 2 (x @ W + rows(x)) * f * s + sum(x): a dynamic shape computation, an initializer,
    a Constant node only the late half reads, and an input (s) that only the late half reads."""
    from onnx import TensorProto, helper, numpy_helper

    w = numpy_helper.from_array(np.arange(6, dtype=np.float32).reshape(3, 2) / 7, "w")
    nodes = [
        helper.make_node("MatMul", ["x", "w"], ["h"]),
        helper.make_node("Shape", ["x"], ["shape"]),
        helper.make_node("Constant", [], ["two"], value=numpy_helper.from_array(np.float32(2.0))),
        helper.make_node("Gather", ["shape", "zero"], ["rows"], axis=0),
        helper.make_node("Cast", ["rows"], ["rows_f"], to=TensorProto.FLOAT),
        helper.make_node("Add", ["h", "rows_f"], ["g"]),
        helper.make_node("Mul", ["g", "f"], ["gf"]),
        helper.make_node("Mul", ["gf", "two"], ["gf2s"]),
        helper.make_node("Mul", ["gf2s", "s"], ["gf2"]),
        helper.make_node("ReduceSum", ["x"], ["x_sum"], keepdims=1),
        helper.make_node("Add", ["gf2", "x_sum"], ["y"]),
    ]
    zero = numpy_helper.from_array(np.array(0, np.int64), "zero")
    graph = helper.make_graph(
        nodes,
        "toy",
        [
            helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3]),
            helper.make_tensor_value_info("s", TensorProto.FLOAT, ["N", 2]),
            helper.make_tensor_value_info("f", TensorProto.FLOAT, ["N", 2]),
        ],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", 2])],
        [w, zero],
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET)], ir_version=ONNX_IR_VERSION
    )
    model.metadata_props.add(key="handtex.model", value="toy")
    return model


def test_the_cut_s_parts_in_turn_are_the_whole_graph():
    model = _toy_graph()
    first, second = split_at_inputs(model, ["f"])
    assert [i.name for i in first.graph.input] == ["x", "s"]
    assert {"f", "s"} <= {i.name for i in second.graph.input}
    assert "s" not in {o.name for o in first.graph.output}  # fed to the second directly
    assert [o.name for o in second.graph.output] == ["y"]
    # the late half's nodes only in the second part; the first ends where the fill is read
    assert {n.op_type for n in first.graph.node} >= {"MatMul", "Shape"}
    assert not {"Mul"} & {n.op_type for n in first.graph.node}
    assert {p.key: p.value for p in second.metadata_props} == {"handtex.model": "toy"}
    rng = np.random.default_rng(0)
    feed = {"x": rng.normal(size=(4, 3)).astype(np.float32)}
    feed["s"], feed["f"] = rng.normal(size=(2, 4, 2)).astype(np.float32)
    want = _run(model, feed)["y"]
    got = _run(second, {**feed, **_run(first, feed)})["y"]
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert not np.allclose(want, 0)


def test_the_cut_refuses_what_it_cannot_split():
    model = _toy_graph()
    with pytest.raises(ValueError, match="not inputs"):
        split_at_inputs(model, ["nope"])
    # an output that does not read the late input: the second part would not make it
    from onnx import TensorProto, helper

    extra = helper.make_tensor_value_info("x_sum", TensorProto.FLOAT, [1, 1])
    model.graph.output.append(extra)
    with pytest.raises(ValueError, match=r"\['x_sum'\] do not depend"):
        split_at_inputs(model, ["f"])


def _residual_completer(seed: int = 0) -> TextureCompleter:
    torch.manual_seed(seed)
    cfg = CompleterConfig(
        **TINY_COMPLETER,
        fill="nearest",
        head_channels=4,
        surface_fill=4,
        surface_extend=True,
        surface_blend=True,
    )
    model = TextureCompleter(cfg).eval()
    for layer in (model.surface[-1], model.surface_gate, model.head[-1]):
        torch.nn.init.normal_(layer.weight, std=0.1)
    return model


@pytest.fixture(scope="module")
def residual_folder(tmp_path_factory):
    """The tiny regressor beside a tiny residual completer with a surface branch, exported
    with its parts."""
    folder = tmp_path_factory.mktemp("residual_parts")
    for path in tiny_model_dir(tmp_path_factory).glob("regressor.onnx"):
        shutil.copy(path, folder / path.name)
    model = _residual_completer()
    export_completer(model, folder / COMPLETER_FILE)
    return folder, model


def test_a_residual_completer_is_exported_with_both_parts(residual_folder):
    folder, model = residual_folder
    whole = folder / COMPLETER_FILE
    paths = completer_part_paths(whole)
    assert sorted(p.name for p in paths.values()) == [
        completer_part_name(COMPLETER_FILE, "fills"),
        completer_part_name(COMPLETER_FILE, "samples"),
    ]
    for part, path in paths.items():
        meta = read_metadata(path)
        assert meta["handtex.model"] == COMPLETER_PART_MODEL
        assert meta[PART_KEY] == part and meta[WHOLE_SHA256_KEY] == file_sha256(whole)
    samples = onnx.load(str(paths["samples"])).graph
    fills = onnx.load(str(paths["fills"])).graph
    assert [i.name for i in samples.input] == ["uv", "rgb", "valid"]
    assert {"fill", "surface_fill_extended"} <= {i.name for i in fills.input}
    worst = completer_parity(model, whole, batches=(1, 2), lengths=(1, 300))
    assert worst["parts"] <= 1e-5 and worst["texture"] <= 1e-4


def test_the_service_completes_with_the_parts_and_the_fills_on_their_threads(residual_folder):
    folder, _ = residual_folder
    models = load_models(folder)
    assert models.completer_parts is not None
    described = models.describe()["texture_completer_parts"]
    assert described["samples"]["metadata"]["part"] == "samples"
    assert "fill" in described["fills"]["inputs"]
    seen = []
    fills = models.completer_fills

    def recording(*args):
        seen.append(threading.current_thread().name)
        return fills(*args)

    models.completer_fills = recording
    rng = np.random.default_rng(3)
    uv, rgb = rng.uniform(0.2, 0.8, (1, 700, 2)), rng.uniform(0.3, 0.7, (1, 700, 3))
    valid = np.ones((1, 700), bool)
    got = models.complete(uv, rgb, valid)
    whole = models.run_completer(models.completer_inputs(uv, rgb, valid))
    np.testing.assert_allclose(got, whole, atol=1e-6)
    assert seen and seen[0].startswith("handtex-fills")
    # and through the pipeline, the empty sample set (one padding sample) included
    pipe = Pipeline(models)
    assert pipe.complete(np.zeros((0, 2)), np.zeros((0, 3))).shape == (224, 224, 3)
    done = pipe.complete_samples(uv[0], rgb[0], seed=2)
    called = pipe.complete_samples(uv[0], rgb[0], seed=2, complete=pipe.complete)
    np.testing.assert_array_equal(done.raw, called.raw)


def test_stale_or_missing_parts_are_ignored_with_a_warning(residual_folder, tmp_path, caplog):
    folder, _ = residual_folder
    for path in folder.glob("*.onnx"):
        shutil.copy(path, tmp_path / path.name)
    whole = tmp_path / COMPLETER_FILE
    paths = completer_part_paths(whole)
    # the whole graph exported again (other weights) over parts that were cut from the first
    other = tmp_path / "other"
    other.mkdir()
    export_completer(_residual_completer(seed=1), other / COMPLETER_FILE)
    shutil.copy(other / COMPLETER_FILE, whole)
    with caplog.at_level(logging.WARNING, logger="handtex.runtime.models"):
        models = load_models(tmp_path)
    assert models.completer_parts is None
    assert "serving it whole" in caplog.text and "re-export" in caplog.text
    rng = np.random.default_rng(5)
    uv, rgb = rng.uniform(0.2, 0.8, (1, 300, 2)), rng.uniform(0.3, 0.7, (1, 300, 3))
    valid = np.ones((1, 300), bool)
    np.testing.assert_array_equal(
        models.complete(uv, rgb, valid),
        models.run_completer(models.completer_inputs(uv, rgb, valid)),
    )
    with pytest.raises(ParityError, match="parts are missing or were cut from another file"):
        completer_parity(_residual_completer(seed=1), whole, batches=(1,), lengths=(5,))
    caplog.clear()
    paths["fills"].unlink()
    with caplog.at_level(logging.WARNING, logger="handtex.runtime.models"):
        models = load_models(tmp_path)
    assert models.completer_parts is None and models.describe()["texture_completer_parts"] is None
    assert "only" in caplog.text


def test_a_completer_without_fills_has_no_parts_and_leaves_none_behind(residual_folder, tmp_path):
    folder, _ = residual_folder
    for path in folder.glob("*.onnx"):
        shutil.copy(path, tmp_path / path.name)
    torch.manual_seed(0)
    plain = TextureCompleter(CompleterConfig(**TINY_COMPLETER)).eval()
    export_completer(plain, tmp_path / COMPLETER_FILE)
    assert not any(p.exists() for p in completer_part_paths(tmp_path / COMPLETER_FILE).values())
    models = load_models(tmp_path)
    assert models.completer_parts is None and models.describe()["texture_completer_parts"] is None


def test_parts_never_run_for_another_graph_and_a_bench_swap_takes_its_own(residual_folder):
    import dataclasses

    from bench.texture_real import open_completer
    from handtex.runtime.models import ModelError

    folder, _ = residual_folder
    models = load_models(folder)
    other = dataclasses.replace(
        models, completer_file=dataclasses.replace(models.completer_file, sha256="0" * 64)
    )
    with pytest.raises(ModelError, match="cut from another graph"):
        other.complete(np.full((1, 4, 2), 0.5), np.full((1, 4, 3), 0.5), np.ones((1, 4), bool))
    # bench texture-real's --completer NAME=PATH: a plain graph swapped into models with parts
    plain = folder / "plain" / COMPLETER_FILE
    plain.parent.mkdir(exist_ok=True)
    torch.manual_seed(2)
    export_completer(TextureCompleter(CompleterConfig(**TINY_COMPLETER)).eval(), plain)
    swapped = open_completer("plain", plain, Pipeline(models), threads=1)
    assert swapped.pipeline.models.completer_parts is None
    rng = np.random.default_rng(6)
    uv, rgb = rng.uniform(0.2, 0.8, (200, 2)), rng.uniform(0.3, 0.7, (200, 3))
    want = ort.InferenceSession(str(plain), providers=["CPUExecutionProvider"]).run(
        None,
        {
            "uv": uv[None].astype(np.float32),
            "rgb": rgb[None].astype(np.float32),
            "valid": np.ones((1, 200), bool),
        },
    )[0][0]
    np.testing.assert_allclose(
        swapped.run(uv, rgb), np.clip(want.transpose(1, 2, 0), 0, 1), atol=1e-6
    )
    # and a residual graph swapped in brings its own parts
    again = open_completer("again", folder / COMPLETER_FILE, Pipeline(models), threads=1)
    assert again.pipeline.models.completer_parts is not None


def test_the_runtime_bench_times_a_residual_completer_with_its_fills(tmp_path):
    # `python -m bench runtime` fed the committed (residual) completer only its samples and
    # failed; it now feeds the fills and times the service's two ways of completing
    import argparse

    from bench.runtime import bench_completer
    from training.stages.warmup import save_completer

    checkpoint = tmp_path / "completer.pt"
    save_completer(checkpoint, _residual_completer(), 1, {})
    args = argparse.Namespace(completer=checkpoint, threads=1, lengths=[60], repeats=1, warmup=0)
    rows = []
    bench_completer(args, tmp_path, rows)
    assert {r["runtime"] for r in rows} == {
        "onnxruntime",
        "torch",
        "its fills (numpy)",
        "fills, then onnxruntime",
        "fills beside its first part",
    }
    assert all(r["p50_ms"] > 0 and r["samples"] == 60 for r in rows)


def test_a_precision_variant_of_a_residual_completer_is_compared_on_its_fills(residual_folder):
    from export.precision import completer_delta

    folder, _ = residual_folder
    # the graph against itself: fed the same fills, no difference (it ran at all before the
    # fix only for completers without fills)
    delta = completer_delta(folder / COMPLETER_FILE, folder / COMPLETER_FILE, length=80)
    assert delta == {"texture_l1_255": 0.0, "texture_max_255": 0.0}


def test_a_graph_is_fed_merged_tokens_only_when_its_metadata_says_so(residual_folder, tmp_path):
    from handtex.onnx_format import TOKEN_SIDE_KEY
    from handtex.runtime.models import ModelError

    folder, model = residual_folder
    assert read_metadata(folder / COMPLETER_FILE)[TOKEN_SIDE_KEY] == "0"  # the default
    assert load_models(folder).token_side == 0
    for path in folder.glob("regressor.onnx"):
        shutil.copy(path, tmp_path / path.name)
    export_completer(model, tmp_path / COMPLETER_FILE, token_side=56)
    models = load_models(tmp_path)
    assert models.token_side == 56 and models.completer_parts is not None
    feed = models.completer_inputs(
        np.full((1, 50, 2), 0.5), np.full((1, 50, 3), 0.5), np.ones((1, 50), bool)
    )
    assert feed["uv"].shape == (1, 1, 2)  # fifty samples in one texel: one token
    graph = onnx.load(str(tmp_path / COMPLETER_FILE))
    for prop in graph.metadata_props:
        if prop.key == TOKEN_SIDE_KEY:
            prop.value = "a lot"
    onnx.save_model(graph, str(tmp_path / COMPLETER_FILE))
    with pytest.raises(ModelError, match="not a side"):
        load_models(tmp_path)


def test_the_export_cli_refuses_a_negative_token_side():
    from export.__main__ import parse_args

    with pytest.raises(SystemExit):
        parse_args(["completer", "--out", "x", "--token-side", "-1"])
    assert parse_args(["completer", "--out", "x", "--token-side", "112"]).token_side == 112


def test_a_graph_trained_on_fewer_surface_steps_is_fed_its_own(residual_folder, tmp_path):
    import dataclasses

    from bench.texture_real import open_completer
    from handtex.runtime.pipeline import Pipeline
    from handtex.surface_fill import SURFACE_EXTENDED_INPUT, SurfaceSteps
    from handtex.texture_fill import texel_means

    folder, model = residual_folder
    assert load_models(folder).surface_steps == SurfaceSteps(20, 50)  # the defaults
    cheap = _residual_completer()
    cheap.config = dataclasses.replace(cheap.config, surface_smoothing=3, surface_extension=7)
    for path in folder.glob("regressor.onnx"):
        shutil.copy(path, tmp_path / path.name)
    export_completer(cheap, tmp_path / COMPLETER_FILE)
    models = load_models(tmp_path)
    assert models.surface_steps == SurfaceSteps(3, 7)
    rng = np.random.default_rng(5)
    uv, rgb, valid = rng.random((1, 200, 2)), rng.random((1, 200, 3)), np.ones((1, 200), bool)
    fill = models.completer_fills(uv, rgb, valid)[SURFACE_EXTENDED_INPUT]
    graph = models.surface_graph
    want = graph.nearest(*texel_means(uv[0], rgb[0], graph.size), 3, 7)
    np.testing.assert_array_equal(fill[0], want)
    # the texture is the torch model's on that same fill (the graph is fed what it learned)
    feed = models.completer_inputs(uv, rgb, valid)
    with torch.no_grad():
        ref = cheap(*(torch.from_numpy(feed[n]) for n in cheap.input_names)).numpy()
    np.testing.assert_allclose(models.complete(uv, rgb, valid), ref, atol=1e-4)
    # a bench that swaps this graph into the service's models feeds it by its own steps
    swapped = open_completer("cheap", tmp_path / COMPLETER_FILE, Pipeline(load_models(folder)), 1)
    assert swapped.pipeline.models.surface_steps == SurfaceSteps(3, 7)


def test_a_completer_graph_naming_bad_steps_does_not_load(residual_folder, tmp_path):
    from handtex.runtime.models import ModelError

    folder, _ = residual_folder
    for path in folder.glob("*.onnx"):
        shutil.copy(path, tmp_path / path.name)
    graph = onnx.load(str(tmp_path / COMPLETER_FILE))
    for prop in graph.metadata_props:
        if prop.key == "handtex.completer_config":
            prop.value = '{"surface_smoothing": "many"}'
    onnx.save_model(graph, str(tmp_path / COMPLETER_FILE))
    with pytest.raises(ModelError, match="surface fill's steps"):
        load_models(tmp_path)
