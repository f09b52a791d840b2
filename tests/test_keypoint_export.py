"""`keypoint_regressor.onnx`: parity with torch, the contract, metadata, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from export.__main__ import main as export_main
from export.keypoint_export import (
    INPUT_NAMES,
    ONNX_OUTPUT_NAMES,
    example_inputs,
    export_keypoint_regressor,
    keypoint_regressor_parity,
)
from export.onnx_export import read_metadata
from export.parity import ParityError, session
from handtex.assets import load_asset
from training.keypoints.model import (
    KeypointRegressor,
    KeypointRegressorConfig,
    save_keypoint_regressor,
)


def _model(seed: int = 0) -> KeypointRegressor:
    torch.manual_seed(seed)
    model = KeypointRegressor(KeypointRegressorConfig(hidden=32, blocks=1))
    torch.nn.init.normal_(model.head.weight, std=0.05)  # not the flat mean hand
    return model.eval()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    path = tmp_path_factory.mktemp("kp") / "keypoint_regressor.onnx"
    asset = load_asset()
    model = _model()
    export_keypoint_regressor(model, path, asset, noise={"sigma_2d": [0.1] * 5})
    return model, asset, path


def test_parity_over_batches(exported):
    model, asset, path = exported
    worst = keypoint_regressor_parity(model, asset, path, batches=(1, 4))
    assert worst["vertices"] < 1e-5 and worst["hand_pose"] < 1e-4


def test_contract_names_shapes_and_dynamic_batch(exported):
    _, asset, path = exported
    sess = session(path)
    assert [i.name for i in sess.get_inputs()] == list(INPUT_NAMES)
    assert [o.name for o in sess.get_outputs()] == list(ONNX_OUTPUT_NAMES)
    kp, world = example_inputs(3)
    out = dict(
        zip(
            ONNX_OUTPUT_NAMES,
            sess.run(None, {"keypoints_2d": kp, "world_landmarks": world}),
            strict=True,
        )
    )
    v = asset.vertices.shape[0]
    assert out["vertices"].shape == (3, v, 3) and out["joints"].shape == (3, 21, 3)
    assert out["keypoints_2d_mesh"].shape == (3, 21, 2) and out["crop_size"].shape == (3,)
    assert out["global_orient"].shape == (3, 1, 3, 3) and out["hand_pose"].shape == (3, 15, 3, 3)
    np.testing.assert_allclose(out["joints"][:, 0], 0.0, atol=1e-6)  # wrist at the origin
    lo, hi = kp.min(1), kp.max(1)
    np.testing.assert_allclose(out["crop_center"], (lo + hi) / 2, rtol=1e-5)
    np.testing.assert_allclose(out["crop_size"], 2.0 * (hi - lo).max(-1), rtol=1e-5)


def test_metadata(exported):
    _, asset, path = exported
    meta = read_metadata(path)
    assert meta["handtex.model"] == "keypoint_regressor"
    assert meta["handtex.asset_sha256"] == asset.sha256
    assert json.loads(meta["handtex.outputs"]) == list(ONNX_OUTPUT_NAMES)
    assert json.loads(meta["handtex.noise_model"]) == {"sigma_2d": [0.1] * 5}
    assert float(meta["handtex.focal_length"]) == 5000.0 and meta["handtex.crop_rescale"] == "2.0"
    assert "commit" in json.loads(meta["handtex.provenance"])


def test_parity_detects_a_mismatch(exported):
    _, asset, path = exported
    with pytest.raises(ParityError):
        keypoint_regressor_parity(_model(seed=1), asset, path, batches=(2,))


def test_cli(tmp_path, capsys):
    ckpt = tmp_path / "kp.pt"
    save_keypoint_regressor(ckpt, _model(), "anny_right", 3, {"data": {"noise": {"a": 1}}})
    out = tmp_path / "out"
    assert (
        export_main(["keypoint-regressor", "--checkpoint", str(ckpt), "--out", str(out), "--quiet"])
        == 0
    )
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["model"] == "keypoint_regressor" and rows[0]["parity"]["joints"] < 1e-5
    meta = read_metadata(out / "keypoint_regressor.onnx")
    assert json.loads(meta["handtex.provenance"])["step"] == 3
    assert json.loads(meta["handtex.noise_model"]) == {"a": 1}
    assert (
        export_main(
            [
                "keypoint-regressor",
                "--checkpoint",
                str(tmp_path / "no.pt"),
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 1
    )


MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.skipif(not (MODELS / "keypoint_regressor.onnx").is_file(), reason="not committed")
def test_committed_model_matches_its_checkpoint():
    from training.keypoints.model import load_keypoint_regressor

    model, state = load_keypoint_regressor(MODELS / "keypoint_regressor.pt")
    asset = load_asset(state["asset"])
    meta = read_metadata(MODELS / "keypoint_regressor.onnx")
    assert meta["handtex.model"] == "keypoint_regressor"
    assert meta["handtex.asset_sha256"] == asset.sha256
    prov = json.loads(meta["handtex.provenance"])
    assert prov["step"] == state["step"]
    worst = keypoint_regressor_parity(model, asset, MODELS / "keypoint_regressor.onnx")
    assert worst["joints"] < 1e-5
