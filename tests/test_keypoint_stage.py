"""The `keypoints` stage: the CPU config builds, a tiny run checkpoints, resumes and saves."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from training.config import from_dict, load_config
from training.keypoints.model import load_keypoint_regressor
from training.run import main
from training.stages import STAGES
from training.stages.keypoints import Config

CPU = Path(__file__).resolve().parents[1] / "configs" / "keypoints_cpu.yaml"


def test_cpu_config_builds_with_the_measured_noise():
    raw = load_config(CPU)
    assert raw["stages"] == ["keypoints"] and "keypoints" in STAGES
    cfg = from_dict(Config, raw["keypoints"])
    assert len(cfg.data.noise.sigma_2d) == 5
    offset = cfg.data.noise.offset_mm
    assert len(offset) == 21 and all(len(r) == 3 for r in offset)
    assert cfg.model.use_world


def test_tiny_run_checkpoints_and_resumes(tmp_path):
    run_dir = tmp_path / "run"
    tiny = [
        "keypoints.model.hidden=32",
        "keypoints.model.blocks=1",
        "keypoints.data.heldout_count=16",
        "keypoints.train.batch_size=8",
        "keypoints.train.steps=4",
        "keypoints.train.eval_every=2",
        "keypoints.train.checkpoint_every=2",
        "keypoints.train.log_every=1",
    ]
    assert main(["--config", str(CPU), f"run_dir={run_dir}", *tiny]) == 0
    stage = run_dir / "keypoints"
    assert sorted(p.name for p in (stage / "checkpoints").glob("step_*.pt")) == [
        "step_0000002.pt",
        "step_0000004.pt",
    ]
    saved = yaml.safe_load((stage / "checkpoints" / "config.yaml").read_text())
    assert saved["stage"] == "keypoints" and saved["train"]["steps"] == 4
    model, state = load_keypoint_regressor(stage / "keypoint_regressor.pt")
    assert model.config.hidden == 32 and state["step"] == 4
    assert "heldout/pa_mpjpe_mm" in state["metrics"]
    assert (
        main(
            [
                "--config",
                str(CPU),
                f"run_dir={run_dir}",
                *tiny[:-4],
                "keypoints.train.steps=6",
                "keypoints.train.eval_every=2",
                "keypoints.train.checkpoint_every=2",
                "keypoints.train.log_every=1",
            ]
        )
        == 0
    )
    steps = [json.loads(line)["step"] for line in (stage / "scalars.jsonl").open()]
    after = steps[len(steps) - steps[::-1].index(4) :]
    assert after[0] == 5 and after[-1] == 6  # continued from step 4, not restarted
    assert load_keypoint_regressor(stage / "keypoint_regressor.pt")[1]["step"] == 6
