"""Texture-guided fine-tuning of the keypoint regressor: its camera, its render targets, a tiny
run of the stage (the texture term reaches the weights, the control's does not exist, it
resumes), and the torch stand-in for the service's keypoint graph."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from export.keypoint_export import example_inputs
from handtex.assets import load_asset
from training.hand import HandLayer
from training.keypoints.finetune import TruthRegressor, crop_camera, predict_rows
from training.keypoints.model import (
    crop_to_image,
    hand_keypoints,
    load_keypoint_regressor,
    project_crop,
)
from training.keypoints.renders import RenderedSet, RendersConfig, load_renders
from training.render import project
from training.run import main
from training.stages.evaluate import pose_metrics

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "finetune_keypoints_cpu.yaml"
COMMITTED = ROOT / "models" / "keypoint_regressor.pt"


@pytest.fixture(scope="module")
def renders(tmp_path_factory) -> tuple[Path, RenderedSet, RenderedSet]:
    folder = tmp_path_factory.mktemp("renders")
    cfg = RendersConfig(
        folder=str(folder), count=6, heldout_count=4, model_dir=str(ROOT / "models")
    )
    train, heldout = load_renders(cfg)
    return folder, train, heldout


def test_crop_camera_is_the_regressors_own_projection():
    model, _ = load_keypoint_regressor(COMMITTED)
    kp, world = example_inputs(5, seed=3)
    with torch.no_grad():
        pred = model(torch.from_numpy(kp), torch.from_numpy(world))
        joints = HandLayer()(pred.global_orient, pred.hand_pose, pred.betas).keypoints
    translation, k = crop_camera(pred)
    pinhole = project(joints + translation[:, None], k)[..., :2]
    crop = crop_to_image(project_crop(joints, pred.cam), pred.crop_center, pred.crop_size)
    assert torch.allclose(pinhole, crop, atol=1e-2)  # pixels


def test_render_targets_are_the_truth_in_the_regressors_frame(renders):
    _, train, _ = renders
    batch = train.batch(np.arange(len(train)))
    rot = torch.cat([batch["global_orient"], batch["hand_pose"]], 1)
    kp = hand_keypoints(HandLayer(load_asset()), rot, batch["betas"])
    # the truth's pose and shape give the truth's root-relative keypoints in the ray frame
    assert torch.allclose(kp, batch["keypoints_3d"], atol=1e-4)
    # the ray frame is a rotation of the camera frame that turns the hand's centre onto +z
    cam = torch.tensor(train.keypoints_3d)
    assert torch.allclose(torch.cdist(kp, kp), torch.cdist(cam, cam), atol=1e-4)
    rel = cam - cam[:, :1]
    centre_cam = (cam.amax(1) + cam.amin(1)) / 2
    r = torch.linalg.lstsq(rel.reshape(-1, 3)[:21], batch["keypoints_3d"][0]).solution  # (3, 3)
    turned = centre_cam[0] @ r
    assert turned[:2].abs().max() < 1e-3 * turned[2]
    assert train.lm_keypoints.shape == (len(train), 21, 2) and (train.presence >= 0).all()
    assert train.meta["engine_revision"] and train.meta["preset"] == "baseline"


def test_cache_is_reloaded_not_rebuilt(renders):
    folder, train, _ = renders
    again, _ = load_renders(RendersConfig(folder=str(folder), count=6, heldout_count=4))
    assert np.array_equal(again.image, train.image) and not list(folder.glob("*.parts"))


def test_predict_rows_pair_each_render_with_its_truth(renders):
    _, _, heldout = renders
    rows = predict_rows(TruthRegressor(heldout), HandLayer(load_asset()), heldout, batch_size=3)
    by = {r["subset"]: r for r in pose_metrics(rows)}
    # 3D is camera-free: the truth's own pose and shape score zero
    assert by["all"]["pa_mpjpe_mm"] < 0.1 and by["all"]["pa_mpvpe_mm"] < 0.1
    # 2D goes through the crop camera, a weak-perspective fiction (f = 5000 px over 256): even
    # the truth's best such camera misses the renders' perspective by a few % of the box
    assert by["all"]["pck@0.15"] > 0.8


def _tiny(run_dir: Path, folder: Path, variant: str, steps: int) -> list[str]:
    return [
        f"run_dir={run_dir}",
        f"finetune.variant={variant}",
        f"finetune.keypoints.renders.folder={folder}",
        "finetune.keypoints.renders.count=6",
        "finetune.keypoints.renders.heldout_count=4",
        f"finetune.keypoints.renders.model_dir={ROOT / 'models'}",
        f"finetune.keypoints.init={COMMITTED}",
        f"finetune.completer={ROOT / 'models' / 'texture_prior.pt'}",
        "finetune.texture.max_samples=300",
        "finetune.keypoints.train.batch_size=2",
        f"finetune.keypoints.train.steps={steps}",
        "finetune.keypoints.train.log_every=1",
        "finetune.keypoints.train.eval_every=2",
        "finetune.keypoints.train.checkpoint_every=2",
    ]


def test_tiny_runs_texture_term_moves_the_weights_and_resumes(renders, tmp_path):
    folder = renders[0]
    for variant in ("H", "control"):
        assert main(["--config", str(CONFIG), *_tiny(tmp_path / variant, folder, variant, 2)]) == 0
    rows = {
        v: [
            json.loads(x)
            for x in (tmp_path / v / "finetune" / "scalars.jsonl").read_text().splitlines()
        ]
        for v in ("H", "control")
    }
    assert all(r["train/tex"] > 0 for r in rows["H"] if "train/loss" in r)
    assert not any("train/tex" in r for r in rows["control"])
    h, _ = load_keypoint_regressor(tmp_path / "H/finetune/keypoint_regressor.pt")
    c, state = load_keypoint_regressor(tmp_path / "control/finetune/keypoint_regressor.pt")
    assert state["step"] == 2 and state["config"]["regressor"] == "keypoints"
    # same seed, same batches: only L_tex can tell the two apart
    diff = max(
        (a - b).abs().max().item() for a, b in zip(h.parameters(), c.parameters(), strict=True)
    )
    assert diff > 0
    base, _ = load_keypoint_regressor(COMMITTED)
    assert any(
        not torch.equal(a, b) for a, b in zip(base.parameters(), c.parameters(), strict=True)
    )
    assert main(["--config", str(CONFIG), *_tiny(tmp_path / "H", folder, "H", 3)]) == 0
    _, resumed = load_keypoint_regressor(tmp_path / "H/finetune/keypoint_regressor.pt")
    assert resumed["step"] == 3


def test_hm_star_trains_a_completer_from_scratch(renders, tmp_path):
    assert main(["--config", str(CONFIG), *_tiny(tmp_path, renders[0], "H&M*", 1)]) == 0
    assert (tmp_path / "finetune" / "completer.pt").exists()


def test_torch_session_answers_like_the_committed_graph():
    from bench.finetune_keypoints import TorchKeypointSession
    from handtex.runtime.models import KEYPOINT_OUTPUTS, load_models

    models = load_models(ROOT / "models", threads=1)
    kp, world = example_inputs(3, seed=1)
    feed = {"keypoints_2d": kp, "world_landmarks": world}
    onnx = models.keypoint_session.run(list(KEYPOINT_OUTPUTS), feed)
    ours = TorchKeypointSession(load_keypoint_regressor(COMMITTED)[0]).run(KEYPOINT_OUTPUTS, feed)
    for name, a, b in zip(KEYPOINT_OUTPUTS, onnx, ours, strict=True):
        assert a.shape == b.shape, name
        assert np.allclose(a, b, atol=1e-3), name


def test_shape_detach_is_refused_where_it_is_not_implemented(tmp_path):
    from training.config import from_dict
    from training.stages import finetune

    cfg = from_dict(finetune.Config, {"regressor": "image", "texture": {"shape_grad": False}})
    with pytest.raises(ValueError, match="shape_grad"):
        finetune.run(cfg, tmp_path)


def test_summary_pairs_each_variant_with_the_control_of_its_seed():
    from bench.finetune_keypoints import summarise

    def scores(occluded: float) -> dict:
        row = {"pck@0.10": occluded, "pa_mpjpe_mm": 10.0}
        return {
            "renders": {"occluded": row},
            "kinematic": {"pa_mpjpe_mm": 5.0},
            "real": {"fitted": {"pck@0.10": 0.8}},
        }

    runs = {"control": {0: scores(0.30), 1: scores(0.20)}, "H": {0: scores(0.32), 1: scores(0.21)}}
    out = summarise(runs)
    h = out["H"]["renders/occluded/pck@0.10"]
    assert h["mean"] == pytest.approx(0.265) and h["n"] == 2
    # the seeds' spread is large (0.30 vs 0.20), the paired gain's is not
    assert h["minus_control"]["mean"] == pytest.approx(0.015)
    assert h["minus_control"]["std"] == pytest.approx(np.std([0.02, 0.01], ddof=1))
    assert "minus_control" not in out["control"]["renders/occluded/pck@0.10"]
    assert out["H"]["real/fitted/pck@0.10"]["minus_control"]["mean"] == pytest.approx(0.0)


def test_a_cache_of_another_engine_revision_is_loaded_never_rendered(renders, tmp_path):
    folder, train, _ = renders
    rev = train.meta["engine_revision"]
    again, _ = load_renders(
        RendersConfig(folder=str(folder), count=6, heldout_count=4, revision=rev)
    )
    assert np.array_equal(again.image, train.image)
    with pytest.raises(FileNotFoundError, match="cannot be rendered here"):
        load_renders(
            RendersConfig(folder=str(tmp_path), count=6, heldout_count=4, revision="0000000")
        )
