"""`python -m training.run`: configs, overrides, the warm-up smoke run and its resume."""

import json
import logging
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from training.checkpoint import load_latest
from training.config import apply_overrides, from_dict, load_config
from training.run import main
from training.stages.warmup import Config, load_completer

SMOKE = Path(__file__).resolve().parents[1] / "configs" / "warmup_smoke.yaml"


def test_overrides_are_typed_and_strict():
    cfg = {"a": {"b": 1, "f": 0.5, "flag": False, "xs": [1, 2]}}
    out = apply_overrides(cfg, ["a.b=3", "a.f=2", "a.flag=true", "a.xs=[4, 5, 6]"])
    assert out["a"] == {"b": 3, "f": 2.0, "flag": True, "xs": [4, 5, 6]}
    assert cfg["a"]["b"] == 1  # the input is not modified
    with pytest.raises(KeyError):
        apply_overrides(cfg, ["a.typo=1"])
    with pytest.raises(TypeError):
        apply_overrides(cfg, ["a.b=hello"])


def test_stage_sections_reject_unknown_keys():
    with pytest.raises(KeyError):
        from_dict(Config, {"train": {"stepz": 3}})
    cfg = from_dict(Config, {"train": {"steps": 7}, "model": {"layers": 2}})
    assert cfg.train.steps == 7 and cfg.model.layers == 2 and cfg.train.batch_size == 16


def test_cpu_config_builds():
    raw = load_config(SMOKE.with_name("warmup_cpu.yaml"))
    cfg = from_dict(Config, raw["warmup"])
    assert cfg.model.layers == 8 and cfg.model.embed_exp == 6


def test_smoke_run_writes_checkpoints_and_resumes(tmp_path):
    run_dir = tmp_path / "run"
    assert main(["--config", str(SMOKE), f"run_dir={run_dir}"]) == 0
    stage = run_dir / "warmup"
    ckpts = sorted((stage / "checkpoints").glob("step_*.pt"))
    assert [p.name for p in ckpts] == ["step_0000003.pt", "step_0000006.pt"]
    saved = yaml.safe_load((stage / "checkpoints" / "config.yaml").read_text())
    assert saved["train"]["steps"] == 6 and saved["stage"] == "warmup"
    steps = [json.loads(line)["step"] for line in (stage / "scalars.jsonl").open()]
    assert steps[-1] == 6
    assert load_completer(stage / "completer.pt").config.layers == 2
    # run again with more steps: it continues from step 6, not from 0
    assert main(["--config", str(SMOKE), f"run_dir={run_dir}", "warmup.train.steps=9"]) == 0
    steps = [json.loads(line)["step"] for line in (stage / "scalars.jsonl").open()]
    assert 2 not in steps[steps.index(6) + 1 :] and steps[-1] == 9
    names = sorted(p.name for p in (stage / "checkpoints").glob("step_*.pt"))
    assert names[-1] == "step_0000009.pt"


def test_a_torn_newest_checkpoint_is_skipped_and_the_run_finishes(tmp_path, caplog):
    """A truncated newest step_*.pt (a full disk, power lost before the rename reached the
    disk): the rerun names it, resumes from the newest good one and finishes."""
    run_dir = tmp_path / "run"
    assert main(["--config", str(SMOKE), f"run_dir={run_dir}"]) == 0
    stage = run_dir / "warmup"
    torn = stage / "checkpoints" / "step_0000006.pt"
    data = torn.read_bytes()
    torn.write_bytes(data[: len(data) // 2])
    with caplog.at_level(logging.INFO, logger="training.checkpoint"):
        assert main(["--config", str(SMOKE), f"run_dir={run_dir}", "warmup.train.steps=9"]) == 0
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and "step_0000006.pt" in warned[0] and "unreadable" in warned[0]
    assert any(
        "resuming from" in r.getMessage() and "step_0000003.pt" in r.getMessage()
        for r in caplog.records
    )
    steps = [json.loads(line)["step"] for line in (stage / "scalars.jsonl").open()]
    assert steps[-1] == 9 and 4 in steps[steps.index(6) + 1 :]  # steps 4.. were redone
    names = sorted(p.name for p in (stage / "checkpoints").iterdir())
    assert "step_0000006.pt.unreadable" in names and names.count("step_0000009.pt") == 1
    assert load_latest(stage / "checkpoints")["step"] == 9


def test_load_latest_with_only_unreadable_checkpoints_starts_afresh(tmp_path, caplog):
    (tmp_path / "step_0000002.pt").write_bytes(b"")
    (tmp_path / "step_0000001.pt").write_bytes(b"PK\x03\x04 not a zip")
    with caplog.at_level(logging.WARNING, logger="training.checkpoint"):
        assert load_latest(tmp_path) is None
    assert len(caplog.records) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "step_0000001.pt.unreadable",
        "step_0000002.pt.unreadable",
    ]


def test_help_explains_itself():
    out = subprocess.run(
        [sys.executable, "-m", "training.run", "--help"], capture_output=True, text=True, check=True
    )
    assert "--config" in out.stdout and "warmup" in out.stdout
