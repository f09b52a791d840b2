"""The committed default models (models/): they load in onnxruntime, carry the metadata the
service configures itself from, match their committed checkpoints in torch, and match a fresh
re-export of those checkpoints (ONNX contract: ARCHITECTURE.md section 7)."""

import json
from pathlib import Path

import numpy as np
import pytest

from export.__main__ import export_completer_checkpoint, export_regressor_checkpoint
from export.onnx_export import read_metadata
from export.parity import (
    REGRESSOR_ATOL,
    TEXTURE_ATOL,
    completer_parity,
    padded_samples,
    random_crops,
    regressor_parity,
    session,
)
from handtex.assets.format import load_asset
from handtex.camera import CROP_SIZE, FOCAL_LENGTH

MODELS = Path(__file__).resolve().parents[1] / "models"
REGRESSOR = MODELS / "regressor.onnx"
COMPLETER = MODELS / "texture_completer.onnx"


@pytest.mark.parametrize("path", [REGRESSOR, COMPLETER], ids=lambda p: p.name)
def test_committed_model_has_the_service_metadata(path):
    assert path.exists(), f"{path} is part of the product: re-export it (models/MODEL_CARD.md)"
    meta = read_metadata(path)
    asset = load_asset()
    assert meta["handtex.crop_size"] == str(CROP_SIZE)
    assert float(meta["handtex.focal_length"]) == FOCAL_LENGTH
    assert meta["handtex.asset_name"] == asset.name
    assert meta["handtex.asset_sha256"] == asset.sha256  # the layout the service rasterises
    assert json.loads(meta["handtex.imagenet_mean"]) and json.loads(meta["handtex.imagenet_std"])
    prov = json.loads(meta["handtex.provenance"])
    assert prov["checkpoint"] and prov["config"] and prov["commit"] and prov["metrics"]


def test_committed_regressor_matches_its_checkpoint_and_a_re_export(tmp_path):
    from training.regressor_loop import load_regressor

    model = load_regressor(MODELS / "regressor.pt")
    regressor_parity(model, REGRESSOR, batches=(1, 3))  # raises past the tolerances
    fresh = export_regressor_checkpoint(MODELS / "regressor.pt", tmp_path, None, 17, False)
    crops = random_crops(2, seed=7)
    names = list(REGRESSOR_ATOL)
    a = session(REGRESSOR).run(names, {"image": crops})
    b = session(fresh["path"]).run(names, {"image": crops})
    for name, x, y in zip(names, a, b, strict=True):
        assert np.abs(x - y).max() <= REGRESSOR_ATOL[name], name
    assert read_metadata(REGRESSOR)["handtex.model"] == "regressor"


def test_committed_completer_matches_its_checkpoint_and_a_re_export(tmp_path):
    from training.stages.warmup import load_completer

    model = load_completer(MODELS / "texture_completer.pt")
    completer_parity(model, COMPLETER, batches=(1, 3), lengths=(1, 37, 1000))
    fresh = export_completer_checkpoint(MODELS / "texture_completer.pt", tmp_path, None, 17, False)
    uv, rgb, valid, _ = padded_samples(2, 500, seed=3)
    # a residual completer's fills (training.texture.completer)
    from handtex.completer_inputs import completer_feed
    from handtex.surface_fill import default_surface_graph

    feeds = completer_feed(
        model.input_names,
        uv,
        rgb,
        valid,
        224,
        lambda: default_surface_graph(model.config.surface_size),
        model.surface_steps,
    )
    a = session(COMPLETER).run(None, feeds)[0]
    b = session(fresh["path"]).run(None, feeds)[0]
    assert a.shape == (2, 3, 224, 224)
    assert np.abs(a - b).max() <= TEXTURE_ATOL


def test_committed_completer_parts_are_cut_from_the_committed_graph():
    # the service serves the parts only when they name this very file; stale parts would
    # silently cost the overlap of the fills (handtex.runtime.models.load_completer_parts)
    from export.onnx_export import completer_part_paths
    from handtex.files import file_sha256
    from handtex.onnx_format import WHOLE_SHA256_KEY

    for part, path in completer_part_paths(COMPLETER).items():
        assert path.exists(), f"{path}: write it with export.onnx_export.write_completer_parts"
        meta = read_metadata(path)
        assert meta[WHOLE_SHA256_KEY] == file_sha256(COMPLETER), f"{path} is stale"
        assert meta["handtex.part"] == part
        # the whole graph's provenance travels with each part
        assert meta["handtex.provenance"] == read_metadata(COMPLETER)["handtex.provenance"]


def test_committed_completer_is_served_merged_tokens():
    # chosen by measurement for these weights (models/MODEL_CARD.md): a re-export must keep
    # it (python -m export completer ... --token-side 112)
    from handtex.onnx_format import TOKEN_SIDE_KEY

    assert read_metadata(COMPLETER)[TOKEN_SIDE_KEY] == "112"


def test_committed_completer_is_fed_the_surface_fill_of_its_checkpoint():
    # the service makes the surface fill by the steps the graph's metadata names; they must
    # be the ones its weights were trained on (the checkpoint's config)
    from handtex.completer_inputs import graph_surface_steps
    from handtex.runtime.models import load_models
    from training.stages.warmup import load_completer

    model = load_completer(MODELS / "texture_completer.pt")
    served = load_models(MODELS, threads=1).surface_steps
    assert served is not None and served == model.surface_steps
    assert graph_surface_steps(model.input_names, read_metadata(COMPLETER)) == served
