"""bench recall's scoring: a found hand is correct once per visible hand, recall by box IoU,
and the hand-free folders skip icons and the samples that show a hand."""

from types import SimpleNamespace

import numpy as np
from PIL import Image

from bench.recall import hand_free_photos, match_visible, recall


def _hand(box, presence=0.9):
    box = np.asarray(box, float)
    return SimpleNamespace(bbox=box, presence=presence)


def test_match_visible_counts_each_visible_hand_once():
    centres = [[50, 50], [300, 300]]
    hands = [
        _hand([0, 0, 100, 100], 0.99),
        _hand([10, 10, 90, 90], 0.8),
        _hand([500, 500, 600, 600]),
    ]
    # The first takes (50, 50); the second, the same hand again, finds it taken; the third
    # holds no visible hand.
    assert match_visible(hands, centres) == (1, 2)
    assert match_visible([], centres) == (0, 0)
    # Two hands, each over its own centre (the nearer one to its box centre wins).
    both = [_hand([0, 0, 400, 400], 0.99), _hand([250, 250, 350, 350], 0.9)]
    assert match_visible(both, [[60, 60], [300, 300]]) == (2, 0)


def test_recall_by_box_iou_and_hand_size():
    boxes = [np.array([0.0, 0, 100, 100]), np.array([0.0, 0, 30, 30])]
    found = [[_hand([10, 10, 110, 110])], [_hand([100, 100, 130, 130])]]
    r = recall(found, boxes)
    assert r["recall"] == 0.5 and r["recall_side>=40px"] == 1.0
    assert r["hands_side>=40px"] == 1 and r["ious"][1] == 0.0


def test_hand_free_photos_skip_icons_and_hands(tmp_path):
    folder = tmp_path / "data"
    folder.mkdir()
    Image.new("RGB", (120, 90), (10, 200, 30)).save(folder / "grass.png")
    Image.new("L", (100, 100), 128).save(folder / "moon.png")
    Image.new("RGB", (32, 32)).save(folder / "icon.png")  # too small to be a photo
    Image.new("RGB", (512, 512)).save(folder / "camera.png")  # shows a hand on a camera
    (folder / "notes.txt").write_text("not an image")
    photos = hand_free_photos([folder])
    assert sorted(photos) == [f"{tmp_path.name}/data/grass.png", f"{tmp_path.name}/data/moon.png"]
    assert photos[f"{tmp_path.name}/data/moon.png"].shape == (100, 100, 3)


def test_pose_variants_get_the_pose_pass_and_the_others_do_not():
    from bench.recall import POSE_VARIANT_NAMES, variants

    all_variants = variants()
    assert set(POSE_VARIANT_NAMES) <= set(all_variants)
    for name, settings in all_variants.items():
        assert (settings.pose != "never") == (name in POSE_VARIANT_NAMES), name
