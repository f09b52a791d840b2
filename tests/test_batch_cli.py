"""`python -m service.batch` on a folder the test makes (two photos, one in a subfolder, a
truncated JPEG, a text file, a photo without a hand), on the committed models: every output
of each photo, the JSON valid against /reconstruct's schema, the corrupt file reported and
skipped, reruns skipping what is done, --format, --overwrite, usage errors, and naming."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from service.batch.__main__ import main
from service.batch.inputs import discover, parse_shard, shard
from service.schemas import HandsResponse, ReconstructResponse

DATA = Path(__file__).parent / "data"
ARGS = ["--threads", "1", "--no-progress"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch_in")
    (root / "sub").mkdir()
    (root / "hand.jpg").write_bytes((DATA / "hand.jpg").read_bytes())
    Image.open(DATA / "hand.jpg").save(root / "sub" / "again.png")
    (root / "broken.jpg").write_bytes((DATA / "hand.jpg").read_bytes()[:3000])
    (root / "notes.txt").write_text("not an image")
    return root


@pytest.fixture(scope="module")
def first_run(folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("batch_out")
    status = main([str(folder), "--out", str(out), *ARGS])
    return out, status, json.loads((out / "summary.json").read_text())


def test_every_output_of_each_photo_and_the_corrupt_file_reported(first_run):
    out, status, summary = first_run
    assert status == 1  # some input failed
    assert (summary["items"], summary["done"], summary["failed"]) == (3, 2, 1)
    assert summary["hands"] == 2 and summary["image_ms_p50"] > 0
    (fail,) = summary["failures"]
    assert fail["path"].endswith("broken.jpg") and "truncated or corrupt" in fail["reason"]
    for name in ("hand", "sub/again"):
        for suffix in (
            ".json",
            "_hand0.glb",
            "_hand0.obj",
            "_hand0.mtl",
            "_hand0_texture.png",
            "_hand0_albedo.png",
            "_overlay.png",
        ):
            assert (out / f"{name}{suffix}").is_file(), f"{name}{suffix}"
    assert not list(out.rglob("broken*")) and not list(out.rglob(".*.tmp"))


def test_json_is_what_reconstruct_answers(first_run):
    out, _, _ = first_run
    body = ReconstructResponse.model_validate_json((out / "hand.json").read_text())
    assert body.side in ("right", "left") and body.texture_png is None
    assert len(body.vertices) > 1000 and len(body.joints_3d) == 21
    # --format all has albedo: its PNG beside the JSON, with the lighting it divides out.
    assert body.albedo_png is None and body.lighting.samples > 0
    albedo = np.asarray(Image.open(out / "hand_hand0_albedo.png"))
    assert albedo.shape == (224, 224, 3)
    x1, y1, x2, y2 = body.bbox
    assert 300 < x1 < x2 < 500 and 140 < y1 < y2 < 280  # the hand of hand.json, 338-465 x


def test_obj_and_glb_are_the_same_textured_mesh(first_run):
    out, _, _ = first_run
    body = json.loads((out / "hand.json").read_text())
    text = (out / "hand_hand0.obj").read_text().splitlines()
    verts = np.array([[float(v) for v in ln.split()[1:]] for ln in text if ln.startswith("v ")])
    faces = [ln for ln in text if ln.startswith("f ")]
    assert len(verts) == len(body["vertices"]) and len(faces) == len(body["faces"])
    # y and z turned (glTF's frame, as the GLB): x kept, y and z negated
    np.testing.assert_allclose(verts, np.array(body["vertices"]) * [1, -1, -1], atol=1e-5)
    mtl = (out / "hand_hand0.mtl").read_text()
    assert "map_Kd hand_hand0_texture.png" in mtl and "mtllib hand_hand0.mtl" in text[1]
    glb = trimesh.load(out / "hand_hand0.glb", force="mesh")
    assert np.allclose(
        np.sort(glb.vertices[:, 0])[[0, -1]], np.sort(verts[:, 0])[[0, -1]], atol=1e-5
    )
    texture = np.asarray(Image.open(out / "hand_hand0_texture.png"))
    assert texture.shape == (224, 224, 3) and texture.std() > 1


def test_rerun_skips_what_is_done_and_overwrite_redoes_it(folder, first_run):
    out, _, _ = first_run
    stamp = os.stat(out / "hand_hand0.glb").st_mtime_ns
    assert main([str(folder), "--out", str(out), *ARGS]) == 1  # the corrupt file again
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["skipped"], summary["done"], summary["failed"]) == (2, 0, 1)
    assert os.stat(out / "hand_hand0.glb").st_mtime_ns == stamp
    single = folder / "hand.jpg"
    assert main([str(single), "--out", str(out), "--overwrite", *ARGS]) == 0
    assert os.stat(out / "hand_hand0.glb").st_mtime_ns != stamp


def test_format_and_hands_all_and_a_photo_without_a_hand(tmp_path):
    grey = tmp_path / "in" / "grey.png"
    grey.parent.mkdir()
    Image.fromarray(np.full((96, 128, 3), 128, np.uint8)).save(grey)
    out = tmp_path / "out"
    assert main([str(grey), "--out", str(out), "--format", "glb", *ARGS]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["no_hand"] == 1 and "no hand found" in summary["records"][0]["reason"]
    assert sorted(p.name for p in out.iterdir()) == ["grey.done", "summary.json"]
    out_all = tmp_path / "all"
    assert main([str(grey), "--out", str(out_all), "--hands", "all", *ARGS]) == 0
    body = HandsResponse.model_validate_json((out_all / "grey.json").read_text())
    assert body.hands == [] and (out_all / "grey_overlay.png").is_file()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["missing_folder"], "no such file or folder"),
        (["IN", "--shard", "2/2"], "expected i/n"),
        (["IN", "--format", "glb,stl"], "unknown stl"),
        (["IN", "--workers", "0"], "--workers must be at least 1"),
    ],
)
def test_usage_errors_say_what_is_wrong(argv, message, folder, tmp_path, capsys):
    argv = [str(folder) if a == "IN" else a for a in argv]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err


def test_names_follow_the_folder_and_stay_unique(tmp_path):
    for rel in ("a/photo.jpg", "a/photo.png", "b/photo.jpg", "c/clip.mp4", "c/readme.md"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"x")
    items = discover(tmp_path)
    assert [(it.name, it.video) for it in items] == [
        ("a/photo_jpg", False),
        ("a/photo_png", False),
        ("b/photo", False),
        ("c/clip", True),
    ]
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "photo_overlay.png").write_bytes(b"x")  # a last run's output
    assert [it.name for it in discover(tmp_path, exclude=tmp_path / "out")] == [
        it.name for it in items
    ]
    listing = tmp_path / "list.txt"
    listing.write_text("# shard 0\nb/photo.jpg\n\nc/clip.mp4\n")
    assert [it.name for it in discover(listing)] == ["b/photo", "c/clip"]


def test_shards_partition_the_list():
    items = list(range(10))
    parts = [shard(items, i, 3) for i in range(3)]
    assert sorted(sum(parts, [])) == items and parts[1] == [1, 4, 7]
    assert parse_shard(None) == (0, 1) and parse_shard("3/4") == (3, 4)


def test_a_missing_model_folder_is_one_clear_error(folder, tmp_path, capsys):
    argv = [str(folder), "--out", str(tmp_path / "o"), "--model-dir", str(tmp_path / "none")]
    assert main([*argv, *ARGS]) == 2
    assert main([*argv, "--workers", "2", *ARGS]) == 2  # before any worker starts
    assert capsys.readouterr().err.count("missing model file(s)") == 2
