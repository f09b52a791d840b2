"""Tiny on-disk datasets in the real formats, written by tests into tmp_path.

Images are dark gradients with one bright square *marker* centred on a chosen
keypoint (at a pixel centre, so the marker's centroid is the keypoint exactly);
after cropping, `marker_centroid` finds it again. `check_hand_sample` is the
structural contract of `HandSample` (shapes and dtypes of every field), shared by
every source's tests, the synthetic engine's included.
"""

from __future__ import annotations

import io
import json
import pickle
import tarfile
from pathlib import Path

import numpy as np
from PIL import Image

from handtex.camera import CROP_SIZE
from training.data.sample import HandSample

MARKED = 8  # the keypoint with the marker drawn on it (index fingertip)
MARKER_HALF = 2  # marker = (2 * MARKER_HALF + 1)^2 pixels


def marker_image(width: int, height: int, marker_xy: tuple[float, float], seed: int = 0):
    """(H, W, 3) uint8: dark gradient + faint noise, a white square centred on marker_xy."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    base = 20 + 30 * xx / width + 10 * yy / height + rng.uniform(0, 4, (height, width))
    img = np.repeat(base[..., None], 3, axis=2)
    img[..., 1] *= 0.8
    col, row = int(np.floor(marker_xy[0])), int(np.floor(marker_xy[1]))
    r = MARKER_HALF
    img[row - r : row + r + 1, col - r : col + r + 1] = 250
    return img.clip(0, 255).astype(np.uint8)


def jpeg_bytes(image: np.ndarray, quality: int = 95) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def marker_centroid(crop: np.ndarray, near: np.ndarray, window: int = 12) -> np.ndarray | None:
    """Brightness-weighted centroid (x, y), crop pixel-edge coordinates, of the marker near `near`.

    None when the window holds no bright pixel.
    """
    x0, y0 = (int(round(v)) for v in near)
    lo_x, lo_y = max(x0 - window, 0), max(y0 - window, 0)
    patch = crop[lo_y : y0 + window, lo_x : x0 + window].astype(np.float64).mean(axis=2)
    weight = np.clip(patch - 128.0, 0.0, None)
    if weight.sum() == 0:
        return None
    yy, xx = np.mgrid[0 : patch.shape[0], 0 : patch.shape[1]]
    return np.array([(weight * (xx + 0.5)).sum(), (weight * (yy + 0.5)).sum()]) / weight.sum() + [
        lo_x,
        lo_y,
    ]


def hand_keypoints(marker_xy: tuple[float, float], spread: float = 30.0, seed: int = 0):
    """(21, 3) full-image keypoints: the MARKED one at marker_xy, the rest around it, conf 1."""
    rng = np.random.default_rng(seed)
    kp = np.ones((21, 3))
    kp[:, :2] = np.asarray(marker_xy) + rng.uniform(-spread, spread, (21, 2))
    kp[MARKED, :2] = marker_xy
    return kp


def hamer_hand(marker_xy, center, scale, right=True, seed=0) -> dict:
    """One per-hand dict as in HaMeR's data.pyd."""
    rng = np.random.default_rng(seed)
    kp3d = np.ones((21, 4), np.float32)
    kp3d[:, :3] = rng.normal(0, 0.05, (21, 3)) + [0.1, -0.05, 0.6]
    return {
        "center": np.asarray(center, np.float32),
        "scale": np.asarray(scale, np.float32),
        "keypoints_2d": hand_keypoints(marker_xy, seed=seed).astype(np.float32),
        "keypoints_3d": kp3d,
        "hand_pose": rng.normal(0, 0.3, 48).astype(np.float32),
        "betas": rng.normal(0, 0.5, 10).astype(np.float32),
        "has_hand_pose": np.array(1.0, np.float32),
        "has_betas": np.array(1.0, np.float32),
        "right": np.array(1.0 if right else 0.0, np.float32),
        "extra_info": {"fitting_loss": np.array({"reprojection_loss": 12.5}, dtype=object)},
    }


def write_tar(path: Path, members: list[tuple[str, bytes]]) -> Path:
    """A plain tar with the given (name, bytes) members, in order (webdataset layout)."""
    with tarfile.open(path, "w") as tar:
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


# Shard fixture: (key, image size (W, H), hands as (marker, center, scale, right)).
SHARD_SAMPLES = [
    ("img_000", (320, 240), [((171.5, 101.5), (150.0, 120.0), (0.5, 0.6), True)]),
    (
        "img_001",
        (320, 240),
        [
            ((80.5, 60.5), (70.0, 70.0), (0.4, 0.4), True),
            ((250.5, 170.5), (240.0, 180.0), (0.4, 0.45), False),
        ],
    ),
]


def write_hamer_shard(path: Path) -> tuple[Path, list[dict]]:
    """A 2-sample shard (3 hands: one image holds a right and a left hand)."""
    members, hands_out = [], []
    for i, (key, (w, h), hands) in enumerate(SHARD_SAMPLES):
        img = marker_image(w, h, hands[0][0], seed=i)
        for marker, *_ in hands[1:]:
            c, r = int(marker[0]), int(marker[1])
            img[r - MARKER_HALF : r + MARKER_HALF + 1, c - MARKER_HALF : c + MARKER_HALF + 1] = 250
        dicts = [
            hamer_hand(m, c, s, right, seed=10 * i + j) for j, (m, c, s, right) in enumerate(hands)
        ]
        hands_out.extend(dicts)
        members += [(f"{key}.jpg", jpeg_bytes(img)), (f"{key}.data.pyd", pickle.dumps(dicts))]
    return write_tar(path, members), hands_out


class Reduces:
    """Pickles as `func(*args)`: what a malicious file does."""

    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


# Eval fixture: (imgname, size, marker, center, scale, right).
EVAL_ROWS = [
    ("seq_a/000001.jpg", (300, 200), (181.5, 91.5), (170.0, 100.0), 0.35, True),
    ("seq_b/000007.jpg", (300, 200), (121.5, 111.5), (130.0, 100.0), 0.3, False),
]


def write_eval_npz(
    root: Path, extra: dict | None = None, drop: tuple[str, ...] = ()
) -> tuple[Path, Path]:
    """A HaMeR-style evaluation npz + its images; returns (npz path, image root)."""
    image_root = root / "images"
    kps, centers, scales, rights = [], [], [], []
    for i, (name, (w, h), marker, center, scale, right) in enumerate(EVAL_ROWS):
        (image_root / name).parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(marker_image(w, h, marker, seed=i)).save(image_root / name, quality=95)
        kps.append(hand_keypoints(marker, spread=20, seed=i))
        centers.append(center)
        scales.append(scale)
        rights.append(1.0 if right else 0.0)
    kps = np.asarray(kps, np.float32)
    kps[1, 3, 2] = 0.0  # an unannotated keypoint
    n = len(EVAL_ROWS)
    data = {
        "imgname": np.array([r[0] for r in EVAL_ROWS]),
        "center": np.asarray(centers, np.float32),
        "scale": np.asarray(scales, np.float32),
        "right": np.asarray(rights, np.float32),
        "hand_keypoints_2d": kps,
        "personid": np.arange(n),
        "extra_info": np.array([{"seq": r[0].split("/")[0]} for r in EVAL_ROWS], dtype=object),
    }
    data.update(extra or {})
    for key in drop:
        data.pop(key)
    path = root / "TEST_fixture_img_all.npz"
    np.savez(path, **data)
    return path, image_root


FREIHAND_FOCAL = 300.0
FREIHAND_SIZE = 224
FREIHAND_MARKERS = [(140.5, 80.5), (90.5, 130.5)]


def freihand_xyz(marker_xy, seed: int) -> np.ndarray:
    """(21, 3) metres whose MARKED joint projects onto marker_xy with FreiHAND-like K."""
    uv = hand_keypoints(marker_xy, spread=25, seed=seed)[:, :2]
    z = 0.6 + np.random.default_rng(seed).uniform(-0.03, 0.03, 21)
    c = FREIHAND_SIZE / 2
    return np.stack(
        [(uv[:, 0] - c) * z / FREIHAND_FOCAL, (uv[:, 1] - c) * z / FREIHAND_FOCAL, z], 1
    )


def write_freihand(root: Path, versions: int = 2, skip: tuple[str, ...] = ()) -> Path:
    """FreiHAND_pub_v2-shaped training split with 2 hands x `versions` image versions."""
    k = [[FREIHAND_FOCAL, 0, FREIHAND_SIZE / 2], [0, FREIHAND_FOCAL, FREIHAND_SIZE / 2], [0, 0, 1]]
    n = len(FREIHAND_MARKERS)
    rng = np.random.default_rng(0)
    files = {
        "training_K.json": [k] * n,
        "training_xyz.json": [freihand_xyz(m, i).tolist() for i, m in enumerate(FREIHAND_MARKERS)],
        "training_mano.json": [rng.normal(0, 0.2, (1, 61)).tolist() for _ in range(n)],
        "training_verts.json": [rng.normal(0, 0.05, (778, 3)).tolist() for _ in range(n)],
    }
    root.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        if name not in skip:
            (root / name).write_text(json.dumps(content))
    rgb = root / "training" / "rgb"
    rgb.mkdir(parents=True)
    for v in range(versions):
        for i, marker in enumerate(FREIHAND_MARKERS):
            img = marker_image(FREIHAND_SIZE, FREIHAND_SIZE, marker, seed=v * n + i)
            Image.fromarray(img).save(rgb / f"{i + n * v:08d}.jpg", quality=95)
    return root


def check_hand_sample(sample: HandSample, crop_size: int = CROP_SIZE) -> None:
    """Assert the full structural contract of `HandSample` (every source must pass it)."""
    assert isinstance(sample, HandSample)
    s = crop_size
    expected = {
        "image": ((s, s, 3), np.uint8),
        "keypoints_2d": ((21, 3), np.float32),
        "keypoints_3d": ((21, 4), np.float32),
        "keypoint_visible": ((21,), np.bool_),
        "box_center": ((2,), np.float32),
        "image_size": ((2,), np.float32),
        "global_orient": ((3,), np.float32),
        "hand_pose": ((45,), np.float32),
        "betas": ((10,), np.float32),
    }
    optional = {
        "cam_t": ((3,), np.float32),
        "intrinsics": ((3, 3), np.float32),
        "vertices": ((None, 3), np.float32),
        "texture": ((224, 224, 3), np.float32),
        "texture_mask": ((224, 224), np.bool_),
        "hand_mask": ((s, s), np.bool_),
    }
    for name, (shape, dtype) in {**expected, **optional}.items():
        value = getattr(sample, name)
        if value is None and name in optional:
            continue
        assert isinstance(value, np.ndarray), f"{name} is {type(value).__name__}"
        assert value.dtype == dtype, f"{name}: dtype {value.dtype}, expected {dtype}"
        assert len(value.shape) == len(shape), f"{name}: shape {value.shape}, expected {shape}"
        assert all(e is None or a == e for a, e in zip(value.shape, shape, strict=True)), name
        assert np.isfinite(value).all() if value.dtype.kind == "f" else True, f"{name} not finite"
    assert isinstance(sample.box_size, float) and sample.box_size > 0
    assert isinstance(sample.right, bool) and isinstance(sample.has_pose, bool)
    assert isinstance(sample.has_betas, bool)
    assert isinstance(sample.name, str) and sample.name
    assert not (sample.keypoint_visible & (sample.keypoints_2d[:, 2] <= 0)).any()
