"""`training.check` and `python -m training.run --check`: every shipped config checked, and
each kind of mistake refused by name before anything trains."""

from __future__ import annotations

import copy
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest
import torch
import yaml

from training.check import GROUPS, Check, ConfigCheckError, check_config
from training.config import apply_overrides, load_config
from training.run import main

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))
A100 = ROOT / "configs" / "a100.yaml"
SMOKE = ROOT / "configs" / "smoke.yaml"

_HAMER_SETS = ("freihand", "h2o3d", "dex", "interhand26m", "coco", "halpe", "mpiinz", "rhd")
_HAMER_SETS += ("mtc", "ho3d")
# Paper-scale configs name data a user supplies: exactly these inputs are missing here.
PAPER_SCALE = {
    "a100.yaml": {
        "base.model.asset",
        "base.model.hamer_checkpoint",
        *(f"{stage}.data.paths[{i}]" for stage in ("base", "finetune") for i in range(10)),
        *(f"evaluate.npz[{i}].{key}" for i in range(4) for key in ("npz", "image_root")),
    },
}


def run_check(config: dict, groups=GROUPS) -> tuple[list[Check], ConfigCheckError | None]:
    lines: list[Check] = []
    try:
        check_config(config, groups, report=lines.append)
    except ConfigCheckError as err:
        return lines, err
    return lines, None


def failed(config: dict, groups=GROUPS) -> ConfigCheckError:
    lines, err = run_check(config, groups)
    assert err is not None, [c.line() for c in lines]
    return err


def smoke(tmp_path: Path, *overrides: str) -> dict:
    return apply_overrides(load_config(SMOKE), [f"run_dir={tmp_path / 'run'}", *overrides])


def test_the_shipped_configs_are_all_found():
    names = {p.name for p in CONFIGS}
    assert {"a100.yaml", "cpu.yaml", "smoke.yaml"} <= names
    assert set(PAPER_SCALE) <= names


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_passes_the_schema(path, monkeypatch):
    monkeypatch.chdir(ROOT)
    config = load_config(path)
    lines, err = run_check(config, ("schema",))
    assert err is None, err
    # every stage section in the file was parsed, listed or not
    sections = {c.key for c in lines if c.ok} - {"run_dir", "stages"}
    assert sections == {k for k in config if k not in ("run_dir", "seed", "stages")}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_has_its_files_or_reports_exactly_the_missing_ones(path, monkeypatch):
    monkeypatch.chdir(ROOT)
    lines, err = run_check(load_config(path), ("schema", "chain", "files"))
    expected = PAPER_SCALE.get(path.name)
    if expected is None:
        assert err is None, f"{path.name} names files this checkout lacks: {err}"
        return
    assert err is not None and err.group == "files", err
    assert {c.key for c in err.failed} == expected
    assert [c for c in lines if not c.ok] == err.failed  # nothing else failed


def test_a100_missing_files_say_what_makes_them(monkeypatch):
    monkeypatch.chdir(ROOT)
    err = failed(load_config(A100))
    by_key = {c.key: c.message for c in err.failed}
    assert "python -m handtex.assets build-mano" in by_key["base.model.asset"]
    assert "assets/mano_right.npz" in by_key["base.model.asset"]
    assert "_DATA/" in by_key["base.model.hamer_checkpoint"]
    assert "freihand-train/*.tar" in by_key["finetune.data.paths[0]"]
    assert "download_training_data.sh" in by_key["finetune.data.paths[0]"]
    assert "hamer_evaluation_data" in by_key["evaluate.npz[0].npz"]


def test_a100_with_its_inputs_in_place_passes_every_check(tmp_path, monkeypatch):
    """Small stand-ins for what a user supplies (HaMeR-format shards and evaluation files,
    an asset, a checkpoint file), at a100.yaml's own paths, which the check reads as the run
    does: relative to the working directory. On this CPU machine the device is `auto`."""
    from _dataset_fixtures import write_eval_npz, write_hamer_shard

    from handtex.assets.format import ASSET_DIR

    config = load_config(A100)
    monkeypatch.chdir(tmp_path)
    for pattern in config["base"]["data"]["paths"]:
        shard = Path(pattern.replace("*", "000000"))
        shard.parent.mkdir(parents=True, exist_ok=True)
        write_hamer_shard(shard)
    npz, images = write_eval_npz(tmp_path / "fixture")
    for entry in config["evaluate"]["npz"]:
        Path(entry["npz"]).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(npz, entry["npz"])
        shutil.copytree(images, entry["image_root"], dirs_exist_ok=True)
    ckpt = Path(config["base"]["model"]["hamer_checkpoint"])
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"")  # the check sees that it is there; loading it is the run's
    asset = Path(config["base"]["model"]["asset"])
    asset.parent.mkdir(parents=True)
    shutil.copy(ASSET_DIR / "anny_right.npz", asset)  # any valid asset file
    err = failed(config)
    assert err.group == "device"  # a100.yaml asks for CUDA
    assert {c.key for c in err.failed} == {"base.device", "finetune.device"}
    for stage in ("base", "finetune"):
        config[stage]["device"] = "auto"
    lines, err = run_check(config)
    assert err is None, err
    assert sum(c.group == "files" for c in lines) == len(PAPER_SCALE["a100.yaml"])
    data = {c.key: c.message for c in lines if c.group == "data"}
    assert "the first hand of 1 shard(s)" in data["finetune.data.paths[9]"]
    assert "one batch of 8 hamer crops (8, 256, 256, 3)" in data["finetune.data"]
    assert "one batch of 64 sample sets" in data["warmup.data"]
    assert "the first of 2 hands" in data["evaluate.npz[3]"]


def a100_with(edit) -> dict:
    config = copy.deepcopy(load_config(A100))
    edit(config)
    return config


def test_a_typo_in_a_copy_of_a100_is_refused_by_its_dotted_key():
    config = a100_with(
        lambda c: c["finetune"]["train"].update(stepz=c["finetune"]["train"].pop("steps"))
    )
    err = failed(config)
    assert err.group == "schema"
    (bad,) = err.failed
    assert bad.key == "finetune.train.stepz"
    assert "did you mean 'steps'" in bad.message


def test_a_wrong_type_is_refused_by_its_dotted_key():
    err = failed(a100_with(lambda c: c["warmup"]["model"].update(layers="eight")))
    (bad,) = err.failed
    assert bad.key == "warmup.model.layers" and "expected int" in bad.message
    err = failed(a100_with(lambda c: c["evaluate"]["npz"][1].update(npz=3)))
    assert [c.key for c in err.failed] == ["evaluate.npz[1].npz"]


def test_unknown_top_level_keys_and_stages_are_refused():
    err = failed(a100_with(lambda c: c.update(finetnue=c["finetune"])))
    assert [c.key for c in err.failed] == ["finetnue"]
    assert "did you mean 'finetune'" in err.failed[0].message
    err = failed(a100_with(lambda c: c.update(stages=["base", "warmpu"])))
    assert [c.key for c in err.failed] == ["stages"] and "warmpu" in err.failed[0].message


@pytest.mark.parametrize(
    ("edit", "key", "words"),
    [
        (lambda c: c["finetune"].update(variant="HM"), "finetune", "finetune.variant"),
        (lambda c: c["base"]["model"].update(preset="hamer-l"), "base.model.preset", "hamer-l"),
        (lambda c: c["base"].update(device="gpu"), "base.device", "'gpu'"),
        (lambda c: c["finetune"].update(device="cuda:1"), "finetune.device", "CUDA_VISIBLE"),
        (lambda c: c["finetune"]["data"].update(source="webdataset"), "finetune.data.source", ""),
        (lambda c: c["warmup"]["model"].update(heads=5), "warmup.model", "heads=5"),
        (
            lambda c: c["warmup"]["model"].update(surface_extension=-5),
            "warmup.model",
            "surface_extension",
        ),
        (lambda c: c["warmup"]["data"].update(engine_preset="+nope"), "warmup.data", "+nope"),
    ],
)
def test_values_a_stage_does_not_implement_are_refused(edit, key, words):
    err = failed(a100_with(edit))
    assert err.group == "schema"
    (bad,) = err.failed
    assert bad.key.startswith(key) and words in bad.line()


def test_stage_inputs_must_chain(tmp_path):
    config = smoke(tmp_path, "stages=[finetune, evaluate]")
    err = failed(config)
    assert err.group == "chain"
    assert {c.key for c in err.failed} == {"finetune.init", "finetune.completer"}
    # an earlier run's outputs chain too
    for stage, name in (("base", "regressor.pt"), ("warmup", "completer.pt")):
        (tmp_path / "run" / stage).mkdir(parents=True)
        (tmp_path / "run" / stage / name).write_bytes(b"")
    lines, err = run_check(config, ("schema", "chain"))
    assert err is None and "earlier run" in {c.key: c for c in lines}["finetune.init"].message
    # a producer listed after its consumer
    err = failed(smoke(tmp_path / "b", "stages=[warmup, finetune, base, evaluate]"))
    assert [c.key for c in err.failed] == ["finetune.init"] and "runs after" in err.failed[
        0
    ].message


def test_a_missing_device_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    config = smoke(tmp_path)
    config["finetune"]["device"] = "cuda"
    err = failed(config, ("schema", "chain", "files", "device"))
    assert [c.key for c in err.failed] == ["finetune.device"]
    assert "no CUDA device" in err.failed[0].message


def test_the_smoke_config_passes_every_check_with_one_batch_of_each_stage(tmp_path):
    lines, err = run_check(smoke(tmp_path))
    assert err is None, err
    data = {c.key: c.message for c in lines if c.group == "data"}
    assert set(data) == {"base.data", "warmup.data", "finetune.data", "evaluate.heldout_count"}
    assert "(2, 256, 256, 3)" in data["base.data"]
    assert not (tmp_path / "run").exists()  # a check writes nothing


def test_each_shard_entry_and_one_batch_are_read(tmp_path):
    """Each `paths` entry has its first sample read (a set downloaded broken is named), then
    one batch of the whole source."""
    from training.data.shards import ShardWriter
    from training.synth.engine import SynthConfig, SyntheticHands

    hands = SyntheticHands(SynthConfig(count=2), seed=0)
    with ShardWriter(tmp_path / "good") as writer:
        for i in range(2):
            writer.write(hands[i])
    bad = tmp_path / "bad.tar"
    bad.write_bytes(b"not a tar file at all" * 50)
    empty = tmp_path / "empty.tar"
    with tarfile.open(empty, "w"):
        pass
    config = smoke(tmp_path, "stages=[base]")
    good = str(tmp_path / "good" / "*.tar")
    config["base"]["data"] = {"source": "shards", "paths": [good]}
    lines, err = run_check(config)
    assert err is None, err
    data = {c.key: c.message for c in lines if c.group == "data"}
    assert set(data) == {"base.data.paths[0]", "base.data"} and "of 2 samples" in data["base.data"]
    config["base"]["data"]["paths"] = [good, str(bad), str(empty)]
    err = failed(config)
    assert err.group == "data"
    assert [c.key for c in err.failed] == ["base.data.paths[1]", "base.data.paths[2]"]
    assert "without a sample" in err.failed[1].message


def test_a_run_checks_before_its_first_step(tmp_path, caplog):
    """A typo late in the config stops `training.run` before the base stage starts."""
    config = load_config(SMOKE)
    config["run_dir"] = str(tmp_path / "run")
    config["evaluate"]["heldout_cuont"] = 4
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump(config))
    assert main(["--config", str(path)]) == 1
    assert not (tmp_path / "run").exists()
    assert any("evaluate.heldout_cuont" in r.getMessage() for r in caplog.records)
    # a missing input too, found before hours of the stages before it
    args = ["--config", str(SMOKE), f"run_dir={tmp_path / 'run'}"]
    assert main([*args, "finetune.completer=nowhere/completer.pt"]) == 1
    assert not (tmp_path / "run" / "base").exists()


def test_the_cli_names_the_typo_without_a_traceback(tmp_path):
    text = A100.read_text().replace(
        "train: {steps: 100000, batch_size: 8", "train: {stepz: 100000, batch_size: 8"
    )
    assert text.count("stepz") == 1
    path = tmp_path / "a100_typo.yaml"
    path.write_text(text)
    out = subprocess.run(
        [sys.executable, "-m", "training.run", "--config", str(path), "--check"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 1
    assert "FAIL schema finetune.train.stepz: unknown key (did you mean 'steps'?)" in out.stderr
    assert "Traceback" not in out.stderr
    out = subprocess.run(
        [sys.executable, "-m", "training.run", "--config", str(tmp_path / "nope.yaml"), "--check"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 1 and "nope.yaml" in out.stderr and "Traceback" not in out.stderr


def test_check_alone_exits_0_on_a_good_config_and_writes_nothing(tmp_path):
    config = ROOT / "configs" / "warmup_smoke.yaml"
    assert main(["--config", str(config), "--check", f"run_dir={tmp_path / 'run'}"]) == 0
    assert not (tmp_path / "run").exists()


def test_help_explains_the_check():
    from training.run import build_parser

    text = " ".join(build_parser().format_help().split())
    assert (
        "--check" in text
        and "one batch of data" in text
        and "--config configs/a100.yaml --check" in text
    )
