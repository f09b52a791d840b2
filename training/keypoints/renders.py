"""Rendered hands with the landmark network's reading of them: the keypoint regressor's
photo-backed samples (texture-guided fine-tuning needs pixels; the kinematic sampler has none).

Per sample of `training.synth.SyntheticHands(seed)` (the 256 x 256 crop, occluders
included, so each keypoint has a visibility label): the front end's given-box path
(`HandFrontEnd.landmarks_in_box`, default settings, side "right": every render is a right
hand) on the crop with the true keypoints' box, as `bench real` runs it on photos with
annotated boxes. Everything lives in crop pixels: the landmark keypoints, the truth's 2D
keypoints and the image share one pixel grid, so the regressor's crop camera renders straight
onto the image that was read.

The cache is one `.npz` (written once; `build` resumes from its chunk files) with the
engine's commit recorded, so a cache made on another engine is never silently reused:
`cache_path` puts the synth engine's git revision in the file name.

`full_renders` yields whole synthetic photos with their 3D truth and pose instead (for
`bench fit --renders` and `training.keypoints.fit_correction`).
"""

from __future__ import annotations

import json
import logging
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

log = logging.getLogger(__name__)

CHUNK = 64  # samples per resumable chunk file
FIELDS = (
    "image",
    "keypoints_2d",
    "visible",
    "keypoints_3d",
    "vertices",
    "global_orient",
    "hand_pose",
    "betas",
    "lm_keypoints",
    "lm_world",
    "presence",
)


def engine_revision(repo: Path | None = None) -> str:
    """Short hash of the last commit touching `training/synth` (+ "-dirty" when its tracked
    files differ from it in the working tree): the render engine the cache was made with."""
    repo = repo or Path(__file__).resolve().parents[2]
    git = ["git", "-C", str(repo)]
    try:
        rev = subprocess.run(
            [*git, "log", "-1", "--format=%h", "--", "training/synth"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        # tracked files only: an untracked file cannot change what the committed engine imports
        dirty = (
            subprocess.run(
                [*git, "diff", "--quiet", "HEAD", "--", "training/synth"], capture_output=True
            ).returncode
            != 0
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return (rev or "unknown") + ("-dirty" if dirty else "")


def cache_path(
    folder: Path, preset: str, seed: int, count: int, revision: str | None = None
) -> Path:
    """`folder/renders_<engine preset>_<engine rev>_s<seed>_n<count>.npz`."""
    name = f"renders_{preset}_{revision or engine_revision()}_s{seed}_n{count}.npz"
    return Path(folder) / name


@dataclass
class RenderedSet:
    """Arrays over N samples (crop pixels, camera frame metres):
    image (N, S, S, 3) uint8; keypoints_2d (N, 21, 2) truth; visible (N, 21) bool;
    keypoints_3d (N, 21, 3) and vertices (N, V, 3) camera frame; global_orient (N, 3) and
    hand_pose (N, 45) axis-angle (camera frame, MANO order); betas (N, 10); the landmark
    network's lm_keypoints (N, 21, 2), lm_world (N, 21, 3) metres (image axes, centred)
    and presence (N,); meta: seed, indices, engine revision."""

    image: np.ndarray
    keypoints_2d: np.ndarray
    visible: np.ndarray
    keypoints_3d: np.ndarray
    vertices: np.ndarray
    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    lm_keypoints: np.ndarray
    lm_world: np.ndarray
    presence: np.ndarray
    meta: dict

    def __len__(self) -> int:
        return len(self.image)

    @classmethod
    def load(cls, path: Path) -> RenderedSet:
        with np.load(path) as z:
            arrays = {k: z[k] for k in FIELDS}
            meta = json.loads(str(z["meta"]))
        return cls(**arrays, meta=meta)

    def batch(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        """Samples `idx` in the `keypoints` stage's batch format (its `losses` take it), plus
        `image` (B, S, S, 3) uint8 and `visible` (B, 21).

        Targets go to the frame the regressor predicts in: the camera turned to look along
        the ray to the hand's centre (`training.keypoints.data.ray_rotations`, the centre of
        the 3D keypoints' box), root-relative; the 2D truth stays in crop pixels."""
        from training.keypoints.data import ray_rotations
        from training.rotations import axis_angle_to_matrix

        f32 = torch.float32
        kp3d = torch.tensor(self.keypoints_3d[idx], dtype=f32)
        centre = (kp3d.amax(1) + kp3d.amin(1)) / 2.0
        ray_t = ray_rotations(centre).transpose(1, 2)  # camera frame -> ray frame
        go = axis_angle_to_matrix(torch.tensor(self.global_orient[idx], dtype=f32))
        hp = axis_angle_to_matrix(torch.tensor(self.hand_pose[idx], dtype=f32).reshape(-1, 15, 3))
        rel = (kp3d - kp3d[:, :1]) @ ray_t.transpose(1, 2)
        return {
            "keypoints_2d": torch.tensor(self.lm_keypoints[idx], dtype=f32),
            "world_landmarks": torch.tensor(self.lm_world[idx], dtype=f32),
            "global_orient": (ray_t @ go)[:, None],
            "hand_pose": hp,
            "betas": torch.tensor(self.betas[idx], dtype=f32),
            "keypoints_3d": rel,
            "keypoints_2d_clean": torch.tensor(self.keypoints_2d[idx], dtype=f32),
            "image": torch.from_numpy(self.image[idx]),
            "visible": torch.from_numpy(self.visible[idx]),
        }


@dataclass
class RendersConfig:
    """Where the caches live (`folder`), the engine preset (`training.synth.presets`;
    "baseline" is the engine's defaults), the training renders (synth `seed`, `count`), the
    held-out renders (`heldout_seed`: the evaluation stage's, used by no training stage;
    `heldout_count`), the models folder holding the front end's graphs, and `revision`: ""
    for the engine of this checkout, else the engine revision of caches made before (loaded,
    never rebuilt: this checkout's engine may render differently)."""

    folder: str = "runs/finetune_keypoints"
    preset: str = "baseline"
    seed: int = 0
    count: int = 1024
    heldout_seed: int = 2_000_003
    heldout_count: int = 256
    model_dir: str = "models"
    revision: str = ""


def load_renders(cfg: RendersConfig) -> tuple[RenderedSet, RenderedSet]:
    """(training set, held-out set), each built on first use (`build`)."""
    from training.synth.presets import preset

    sets = []
    for seed, count in ((cfg.seed, cfg.count), (cfg.heldout_seed, cfg.heldout_count)):
        path = cache_path(Path(cfg.folder), cfg.preset, seed, count, cfg.revision or None)
        if cfg.revision and cfg.revision != engine_revision() and not path.exists():
            raise FileNotFoundError(
                f"no cache {path}: revision {cfg.revision} is not this "
                f"checkout's engine ({engine_revision()}), so it cannot "
                "be rendered here"
            )
        sets.append(
            build(
                path, seed, count, Path(cfg.model_dir), preset(cfg.preset, count=count), cfg.preset
            )
        )
    return sets[0], sets[1]


def read_sample(sample, frontend) -> dict[str, np.ndarray]:
    """One `HandSample` and the landmark network's reading of it, given its true box."""
    kp = sample.keypoints_2d[:, :2].astype(np.float64)
    box = np.concatenate([kp.min(0), kp.max(0)])
    hand = frontend.landmarks_in_box(sample.image, box, side="right")
    return {
        "image": sample.image,
        "keypoints_2d": sample.keypoints_2d[:, :2],
        "visible": sample.keypoint_visible.astype(bool),
        "keypoints_3d": sample.keypoints_3d[:, :3],
        "vertices": sample.vertices,
        "global_orient": sample.global_orient,
        "hand_pose": sample.hand_pose,
        "betas": sample.betas,
        "lm_keypoints": hand.keypoints.astype(np.float32),
        "lm_world": (hand.world_landmarks - hand.world_landmarks.mean(0)).astype(np.float32),
        "presence": np.float32(hand.presence),
    }


def build(
    path: Path,
    seed: int,
    count: int,
    model_dir: Path = Path("models"),
    synth_config=None,
    preset: str = "baseline",
) -> RenderedSet:
    """Render samples 0..count-1 of `SyntheticHands(synth_config, seed)`, read each with the
    landmark network, save to `path` (and return the set). Chunks of `CHUNK` samples go to
    `path`'s `.parts/` folder first, so an interrupted build resumes where it stopped."""
    path = Path(path)
    if path.exists():
        return RenderedSet.load(path)
    revision = engine_revision()  # before rendering: the engine this process imports now
    from handtex.frontend.pipeline import HandFrontEnd
    from handtex.runtime.models import load_models
    from training.synth.engine import SynthConfig, SyntheticHands

    models = load_models(model_dir, threads=1)
    frontend = HandFrontEnd(models.frontend.palm, models.frontend.landmarks)
    ds = SyntheticHands(synth_config or SynthConfig(count=count), seed)
    parts = path.with_name(path.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)
    chunks = []
    for start in tqdm(range(0, count, CHUNK), desc=f"renders seed {seed}"):
        part = parts / f"{start:07d}.npz"
        chunks.append(part)
        if part.exists():
            continue
        rows = [read_sample(ds[i], frontend) for i in range(start, min(count, start + CHUNK))]
        tmp = part.with_name(part.stem + ".tmp.npz")
        np.savez(tmp, **{k: np.stack([r[k] for r in rows]) for k in FIELDS})
        tmp.replace(part)
    arrays = {k: [] for k in FIELDS}
    for part in chunks:
        with np.load(part) as z:
            for k in FIELDS:
                arrays[k].append(z[k])
    merged = {k: np.concatenate(v) for k, v in arrays.items()}
    meta = {
        "seed": seed,
        "count": count,
        "preset": preset,
        "engine_revision": revision,
        "frontend": "HandFrontEnd.landmarks_in_box, default settings, side right",
    }
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **merged, meta=np.asarray(json.dumps(meta)))
    tmp.replace(path)
    for part in chunks:
        part.unlink()
    parts.rmdir()
    log.info(
        "wrote %s: %d renders, median presence %.2f",
        path,
        count,
        float(np.median(merged["presence"])),
    )
    return RenderedSet(**merged, meta=meta)


@dataclass
class FullRender:
    """One synthetic photo for end-to-end 3D scoring: image (H, W, 3) uint8; keypoints_2d
    (21, 2) pixels and keypoints_3d (21, 3) metres in its camera frame (our asset's joint
    definitions), intrinsics (3, 3) and the keypoints' box (4,); side "right" or "left" (a
    left hand is the engine's right hand mirrored in the photo, x -> W - x, its 3D truth
    x -> -x); the right hand's pose: global_orient (3,) and hand_pose (45,) axis-angle in
    the camera frame of the unmirrored render, betas (10,); index: the engine's sample."""

    image: np.ndarray
    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    intrinsics: np.ndarray
    box: np.ndarray
    side: str
    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    index: int


def full_renders(seed: int, count: int, synth_config=None, mirror_every_other: bool = True):
    """Yield `count` `FullRender`s of `SyntheticHands(synth_config, seed).full_image` (the
    engine's default, realistic configuration unless given), every other one mirrored into a
    left hand (the engine makes right hands; photos show both)."""
    from training.synth.engine import SynthConfig, SyntheticHands

    ds = SyntheticHands(synth_config or SynthConfig(count=count), seed)
    for i in range(count):
        full = ds.full_image(i)
        # The hand's pose, drawn again from the sample's own rng without rendering (the
        # full image draws the same scene first).
        scene = ds._draw_scene(ds.rng(i))
        image = full.image
        kp2d = full.keypoints_2d.astype(np.float64)
        kp3d = full.keypoints_3d.astype(np.float64)
        side = "right"
        if mirror_every_other and i % 2:
            image = np.ascontiguousarray(image[:, ::-1])
            kp2d = np.stack([image.shape[1] - kp2d[:, 0], kp2d[:, 1]], 1)
            kp3d = kp3d * np.array([-1.0, 1.0, 1.0])
            side = "left"
        yield FullRender(
            image=image,
            keypoints_2d=kp2d,
            keypoints_3d=kp3d,
            intrinsics=full.intrinsics.astype(np.float64),
            box=np.concatenate([kp2d.min(0), kp2d.max(0)]),
            side=side,
            global_orient=np.asarray(scene.global_orient, np.float64).reshape(3),
            hand_pose=np.asarray(scene.hand_pose, np.float64).reshape(45),
            betas=np.asarray(scene.betas, np.float64).reshape(10),
            index=i,
        )
