"""Scale-out at small scale: `--shard i/n` as separate processes (what a SLURM array or any
scheduler runs; torch blocked in them), the shards' outputs partition the inputs and
`service.batch.merge` sums them and names a missing shard; `--workers 2` gives the same
answers as one process."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from service.batch.__main__ import main

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("shard_in")
    photo = Image.open(DATA / "hand.jpg")
    photo.save(root / "a_right.jpg")
    photo.transpose(Image.Transpose.FLIP_LEFT_RIGHT).save(root / "b_left.png")
    photo.resize((320, 240)).save(root / "c_small.webp")
    return root


# The batch command runs where the service runs, without torch: a finder that refuses it
# (scipy looks torch up in sys.modules, so it must not be a None entry there).
NO_TORCH = """
import runpy, sys
class NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "torch":
            raise ImportError("torch is blocked: service.batch must not import it")
sys.meta_path.insert(0, NoTorch())
sys.argv = ["service.batch", *sys.argv[1:]]
runpy.run_module("service.batch", run_name="__main__")
"""


def batch(*argv: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-c", NO_TORCH, *argv, "--threads", "1", "--no-progress"]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_shards_as_processes_partition_the_inputs_and_merge(folder, tmp_path):
    out = tmp_path / "out"
    for i in range(2):
        proc = batch(str(folder), "--out", str(out), "--shard", f"{i}/2", "--format", "json")
        assert proc.returncode == 0, proc.stderr
    parts = [json.loads((out / f"summary-{i}-of-2.json").read_text()) for i in range(2)]
    names = [[r["name"] for r in part["records"]] for part in parts]
    assert names == [["a_right", "c_small"], ["b_left"]]  # round-robin over the sorted list
    merge = subprocess.run(
        [sys.executable, "-m", "service.batch.merge", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert merge.returncode == 0, merge.stderr
    merged = json.loads((out / "summary.json").read_text())
    assert (merged["items"], merged["done"], merged["missing_shards"]) == (3, 3, [])
    assert sorted(p.name for p in out.glob("*.json") if "summary" not in p.name) == [
        "a_right.json",
        "b_left.json",
        "c_small.json",
    ]
    (out / "summary-1-of-2.json").unlink()
    again = subprocess.run(
        [sys.executable, "-m", "service.batch.merge", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert again.returncode == 1 and "missing shard(s) [1] of 2" in again.stderr
    assert json.loads((out / "summary.json").read_text())["missing_shards"] == [1]


def test_two_workers_answer_what_one_process_answers(folder, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    assert (
        main(
            [str(folder), "--out", str(one), "--format", "json", "--threads", "1", "--no-progress"]
        )
        == 0
    )
    assert (
        main(
            [
                str(folder),
                "--out",
                str(two),
                "--format",
                "json",
                "--workers",
                "2",
                "--threads",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    for name in ("a_right", "b_left", "c_small"):
        a = json.loads((one / f"{name}.json").read_text())
        b = json.loads((two / f"{name}.json").read_text())
        assert a["side"] == b["side"]
        np.testing.assert_allclose(a["keypoints_2d"], b["keypoints_2d"], atol=1e-3)
    sides = {n: json.loads((one / f"{n}.json").read_text())["side"] for n in ("a_right", "b_left")}
    assert sides == {"a_right": "right", "b_left": "left"}
