"""ONNX export (export/): tiny regressor and completer, onnxruntime parity against torch,
dynamic B and L, padding ignored, metadata and the CLI."""

import json

import onnx
import pytest
import torch

from export.__main__ import main
from export.onnx_export import (
    COMPLETER_FILE,
    REGRESSOR_FILE,
    export_completer,
    export_regressor,
    provenance,
    read_metadata,
)
from export.parity import (
    TEXTURE_ATOL,
    VERTEX_ATOL,
    ParityError,
    completer_parity,
    regressor_parity,
    session,
)
from handtex.assets.format import load_asset
from handtex.camera import CROP_SIZE, FOCAL_LENGTH, IMAGENET_MEAN, IMAGENET_STD
from handtex.onnx_format import ONNX_OPSET
from training.models import ONNX_OUTPUT_NAMES, Regressor
from training.texture.completer import TEXTURE_SIZE, CompleterConfig, TextureCompleter

TINY_COMPLETER = dict(embed_exp=4, layers=2, heads=2, decoder_channels=[16, 16, 8, 8, 4])


@pytest.fixture(scope="module")
def regressor_export(tmp_path_factory):
    torch.manual_seed(0)
    model = Regressor("tiny").eval()
    path = tmp_path_factory.mktemp("onnx") / REGRESSOR_FILE
    prov = provenance("tiny.pt", {"preset": "tiny"}, {"pa_mpjpe_mm": 12.5}, 3)
    export_regressor(model, path, load_asset(), prov)
    return model, path


@pytest.fixture(scope="module")
def completer_export(tmp_path_factory):
    torch.manual_seed(0)
    model = TextureCompleter(CompleterConfig(**TINY_COMPLETER)).eval()
    path = tmp_path_factory.mktemp("onnx") / COMPLETER_FILE
    export_completer(model, path)
    return model, path


def _dims(value_info) -> list:
    return [d.dim_param or d.dim_value for d in value_info.type.tensor_type.shape.dim]


def test_regressor_parity_batches(regressor_export):
    model, path = regressor_export
    worst = regressor_parity(model, path, batches=(1, 3))
    assert worst["vertices"] <= VERTEX_ATOL and worst["joints"] <= VERTEX_ATOL
    assert set(worst) == set(ONNX_OUTPUT_NAMES)


def test_regressor_graph_contract(regressor_export):
    _, path = regressor_export
    graph = onnx.load(str(path)).graph
    assert [i.name for i in graph.input] == ["image"]
    assert graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    assert _dims(graph.input[0]) == ["B", CROP_SIZE, CROP_SIZE, 3]
    assert [o.name for o in graph.output] == list(ONNX_OUTPUT_NAMES)
    assert all(_dims(o)[0] == "B" for o in graph.output)
    outs = session(path).run(
        None, {"image": torch.zeros(3, 256, 256, 3, dtype=torch.uint8).numpy()}
    )
    shapes = dict(zip(ONNX_OUTPUT_NAMES, (o.shape for o in outs), strict=True))
    v = load_asset().vertices.shape[0]
    assert shapes == {
        "vertices": (3, v, 3),
        "joints": (3, 21, 3),
        "keypoints_2d": (3, 21, 2),
        "cam": (3, 3),
        "global_orient": (3, 1, 3, 3),
        "hand_pose": (3, 15, 3, 3),
        "betas": (3, 10),
    }
    opset = {o.domain: o.version for o in onnx.load(str(path)).opset_import}
    assert opset[""] == ONNX_OPSET


def test_regressor_metadata(regressor_export):
    _, path = regressor_export
    meta = read_metadata(path)
    asset = load_asset()
    assert int(meta["handtex.crop_size"]) == CROP_SIZE
    assert float(meta["handtex.focal_length"]) == FOCAL_LENGTH
    assert json.loads(meta["handtex.imagenet_mean"]) == list(IMAGENET_MEAN)
    assert json.loads(meta["handtex.imagenet_std"]) == list(IMAGENET_STD)
    assert meta["handtex.asset_name"] == asset.name
    assert meta["handtex.asset_sha256"] == asset.sha256
    assert int(meta["handtex.texture_size"]) == TEXTURE_SIZE
    assert "not translated" in meta["handtex.vertex_frame"]
    prov = json.loads(meta["handtex.provenance"])
    assert prov["config"] == {"preset": "tiny"} and prov["metrics"] == {"pa_mpjpe_mm": 12.5}
    assert prov["step"] == 3 and "commit" in prov


def test_completer_parity_shapes_and_padding(completer_export):
    model, path = completer_export
    worst = completer_parity(model, path, batches=(1, 3), lengths=(1, 37, 5000))
    assert worst["texture"] <= TEXTURE_ATOL
    assert worst["padding"] <= TEXTURE_ATOL


def test_completer_graph_contract_and_metadata(completer_export):
    model, path = completer_export
    graph = onnx.load(str(path)).graph
    assert [i.name for i in graph.input] == ["uv", "rgb", "valid"]
    assert graph.input[2].type.tensor_type.elem_type == onnx.TensorProto.BOOL
    assert [_dims(i) for i in graph.input] == [["B", "L", 2], ["B", "L", 3], ["B", "L"]]
    assert [o.name for o in graph.output] == ["texture"]
    assert _dims(graph.output[0]) == ["B", 3, TEXTURE_SIZE, TEXTURE_SIZE]
    meta = read_metadata(path)
    assert int(meta["handtex.texture_size"]) == TEXTURE_SIZE
    assert meta["handtex.asset_sha256"] == load_asset().sha256
    assert json.loads(meta["handtex.completer_config"])["layers"] == TINY_COMPLETER["layers"]
    assert "commit" in json.loads(meta["handtex.provenance"])


def test_parity_detects_a_mismatch(completer_export):
    model, path = completer_export
    other = TextureCompleter(CompleterConfig(**TINY_COMPLETER))
    other.load_state_dict(model.state_dict())
    with torch.no_grad():
        other.decoder[-1].bias.add_(0.5)
    with pytest.raises(ParityError, match="texture"):
        completer_parity(other.eval(), path, batches=(1,), lengths=(37,))


def test_cli_all(tmp_path, capsys):
    from training.regressor_loop import save_regressor
    from training.stages.warmup import save_completer

    torch.manual_seed(1)
    reg_ckpt, comp_ckpt = tmp_path / "regressor.pt", tmp_path / "completer.pt"
    save_regressor(reg_ckpt, Regressor("tiny"), "anny_right", 5, {"preset": "tiny"})
    save_completer(comp_ckpt, TextureCompleter(CompleterConfig(**TINY_COMPLETER)), 7, {"x": 1})
    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps({"l1": 0.1}))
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
            "--metrics",
            str(metrics),
            "--quiet",
        ]
    )
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["model"] for r in rows] == ["regressor", "texture_completer"]
    assert rows[0]["parity"]["vertices"] <= VERTEX_ATOL
    assert rows[1]["parity"]["texture"] <= TEXTURE_ATOL
    prov = json.loads(read_metadata(out / COMPLETER_FILE)["handtex.provenance"])
    assert prov["step"] == 7 and prov["metrics"] == {"l1": 0.1}
    assert json.loads(read_metadata(out / REGRESSOR_FILE)["handtex.provenance"])["step"] == 5


def test_cli_missing_checkpoint(tmp_path):
    assert (
        main(
            [
                "regressor",
                "--checkpoint",
                str(tmp_path / "nope.pt"),
                "--out",
                str(tmp_path),
                "--quiet",
            ]
        )
        == 1
    )


@pytest.mark.parametrize(
    ("options", "surface"),
    [
        ({}, "surface_fill"),
        ({"surface_extend": True, "surface_blend": True}, "surface_fill_extended"),
    ],
)
def test_a_surface_branch_exports_with_both_fills_as_inputs(tmp_path, options, surface):
    # the residual completer with a surface branch (issue 23): fill and its surface fill come
    # after the samples, and the graph agrees with torch on them (export.parity feeds both)
    torch.manual_seed(0)
    cfg = CompleterConfig(
        **TINY_COMPLETER, fill="nearest", head_channels=4, surface_fill=4, **options
    )
    model = TextureCompleter(cfg).eval()
    torch.nn.init.normal_(model.surface[-1].weight, std=0.1)
    if cfg.surface_blend:
        torch.nn.init.normal_(model.surface_gate.weight, std=0.1)
    path = export_completer(model, tmp_path / COMPLETER_FILE)
    graph = onnx.load(str(path)).graph
    assert [i.name for i in graph.input] == ["uv", "rgb", "valid", "fill", surface]
    assert _dims(graph.input[4]) == ["B", 4, TEXTURE_SIZE, TEXTURE_SIZE]
    worst = completer_parity(model, path, batches=(1, 2), lengths=(1, 300))
    assert worst["texture"] <= TEXTURE_ATOL and worst["padding"] <= TEXTURE_ATOL
