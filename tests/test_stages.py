"""The smoke config runs base -> warmup -> finetune -> evaluate; base resumes exactly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from training.config import apply_overrides, load_config
from training.distributed import DistInfo, StepBatchSampler
from training.run import run

SMOKE = Path(__file__).resolve().parents[1] / "configs" / "smoke.yaml"


def smoke(tmp: Path, *overrides: str) -> dict:
    return apply_overrides(load_config(SMOKE), [f"run_dir={tmp}", *overrides])


def test_smoke_end_to_end(tmp_path):
    results = run(smoke(tmp_path))
    assert set(results) == {"base", "warmup", "finetune", "evaluate"}
    for path in (
        "base/regressor.pt",
        "warmup/completer.pt",
        "finetune/regressor.pt",
        "finetune/checkpoints/config.yaml",
        "evaluate/metrics.json",
    ):
        assert (tmp_path / path).exists(), path
    assert results["finetune"]["train/tex"] > 0  # the texture path ran
    table = json.loads((tmp_path / "evaluate/metrics.json").read_text())["synthetic"]
    assert [r["subset"] for r in table] == ["all", "visible", "occluded"]
    assert all(0 <= r["pck@0.10"] <= 1 for r in table if r["pck@0.10"] is not None)


@pytest.mark.parametrize("variant", ["control", "H&M*"])
def test_finetune_variants(tmp_path, variant):
    cfg = smoke(tmp_path, f"finetune.variant={variant}")
    cfg["stages"] = ["base", "finetune"]
    cfg["base"]["train"]["steps"] = 1
    cfg["finetune"]["train"]["steps"] = 1
    out = run(cfg)["finetune"]
    assert ("train/tex" in out) == (variant != "control")
    assert (tmp_path / "finetune/completer.pt").exists() == (variant == "H&M*")


def test_finetune_missing_completer_is_a_clear_error(tmp_path):
    cfg = smoke(tmp_path, "finetune.completer=nowhere/completer.pt")
    cfg["stages"] = ["base", "finetune"]
    cfg["base"]["train"]["steps"] = 1
    with pytest.raises(FileNotFoundError, match="completer.pt"):
        run(cfg)


def test_base_resumes_from_the_saved_step(tmp_path):
    def base_only(d: Path) -> dict:
        cfg = smoke(d)
        cfg["stages"] = ["base"]
        return cfg

    run(base_only(tmp_path / "a"))  # uninterrupted: 4 steps
    b = tmp_path / "b"
    run(base_only(b))
    ckpts = b / "base" / "checkpoints"
    (ckpts / "step_0000004.pt").unlink()  # as if killed after the step-2 checkpoint
    (b / "base" / "regressor.pt").unlink()
    scalars = b / "base" / "scalars.jsonl"
    scalars.write_text("")
    run(base_only(b))
    steps = [json.loads(line)["step"] for line in scalars.read_text().splitlines()]
    assert steps == [4]  # resumed at 2: only step 4 was logged again
    wa = torch.load(tmp_path / "a/base/regressor.pt", weights_only=False)["model"]
    wb = torch.load(b / "base/regressor.pt", weights_only=False)["model"]
    for key in wa:
        torch.testing.assert_close(wa[key], wb[key], msg=key)


def test_step_batches_shard_over_ranks_and_resume():
    full = list(StepBatchSampler(10, 4, seed=1, start=0, steps=5))
    assert [len(b) for b in full] == [4] * 5
    assert sorted(i for b in full[:2] for i, e in b if e == 0)[:8] == sorted(
        i for b in full[:2] for i, e in b
    )
    assert list(StepBatchSampler(10, 4, seed=1, start=3, steps=5)) == full[3:]
    ranks = [
        list(StepBatchSampler(10, 2, 1, 0, 5, DistInfo(rank=r, world_size=2))) for r in range(2)
    ]
    merged = [sorted(ranks[0][s] + ranks[1][s]) for s in range(5)]
    assert merged == [sorted(b) for b in full]
