"""FreiHAND in its own release layout (FreiHAND_pub_v2), yielding `HandSample`s.

Layout (verified against the dataset's `fh_utils.py` as copied in several public
loaders): under `root`, `{split}_K.json` (N, 3, 3) intrinsics, `{split}_xyz.json`
(N, 21, 3) joints in metres in the camera frame, `{split}_mano.json` (N, 1, 61),
`{split}_verts.json` (N, 778, 3), and images `{split}/rgb/%08d.jpg`, for split
`training` (N = 32560 unique hands) or `evaluation` (N = 3960). A training hand exists
in four image versions, `gs`, `hom`, `sample`, `auto` (green screen, homogenised,
two auto-colourisations), the image of version v being number `i + N * v`; the
evaluation split has only `gs`. Keypoints project with K: uv = (K xyz)[:2] / z.
The 61 MANO values split as pose (48, axis-angle, global orient first), shape (10),
then uv_root (2) and scale (1) of FreiHAND's fitting (*not* a translation; ignored).

Assumed, not verified here: the 21 joints are in OpenPose order (wrist, then thumb,
index, middle, ring, pinky from base to tip), which is how HaMeR's `eval.py` feeds its
OpenPose-order `keypoints_3d` straight to FreiHAND's evaluation; every hand is a right
hand; K's principal point uses this project's pixel convention (FreiHAND's ~112 on a
224 image is its centre in edge coordinates); the pose is passed through as stored.
No visibility labels: `keypoint_visible` is "inside the image". Box: the tight box of
the projected keypoints times `rescale`, cropped by `training.data.crop`.
`{split}_verts.json` is large (about 1 GB for training): it is read only when
`with_vertices` is set; vertices use MANO's 778-vertex topology, not our asset's.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from handtex.camera import BBOX_RESCALE, CROP_SIZE
from handtex.raster import project
from training.data.crop import box_from_keypoints, crop_hand_sample, read_rgb, split_mano_pose
from training.data.sample import HandSample

log = logging.getLogger(__name__)

SPLITS = ("training", "evaluation")
VERSIONS = ("gs", "hom", "sample", "auto")
MANO_PARAM_COUNT = 61


def project_keypoints(xyz: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Camera-frame points (21, 3) and K (3, 3) -> (21, 3) pixels + confidence 1."""
    out = np.ones((len(xyz), 3))
    out[:, :2] = project(xyz, intrinsics)[:, :2]
    return out


def _load_json(path: Path, what: str) -> list[Any]:
    if not path.is_file():
        raise FileNotFoundError(f"FreiHAND {what} file {path} does not exist")
    with path.open() as fh:
        data = json.load(fh)
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a JSON list, found {type(data).__name__}")
    return data


class FreiHandDataset:
    """FreiHAND's training or evaluation split as an indexable dataset of `HandSample`s.

    Args:
        root: folder holding `{split}_K.json` ... and `{split}/rgb/`.
        split: "training" or "evaluation".
        versions: which image versions to include (training: any of VERSIONS; index
            i covers version `versions[i // N]`, hand `i % N`).
        rescale: crop side / longer side of the keypoints' tight box.
        with_vertices: also read `{split}_verts.json` into `HandSample.vertices`.
        crop_size: side of the output crops.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "training",
        versions: Sequence[str] = ("gs",),
        rescale: float = BBOX_RESCALE,
        with_vertices: bool = False,
        crop_size: int = CROP_SIZE,
    ) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        bad = [v for v in versions if v not in VERSIONS]
        if bad or not versions:
            raise ValueError(f"versions must be a non-empty subset of {VERSIONS}, got {versions}")
        if split == "evaluation" and tuple(versions) != ("gs",):
            raise ValueError("FreiHAND's evaluation split has only the 'gs' version")
        self.root = Path(root)
        self.split = split
        self.versions = tuple(versions)
        self.rescale = rescale
        self.crop_size = crop_size
        self.image_dir = self.root / split / "rgb"
        if not self.image_dir.is_dir():
            raise FileNotFoundError(f"FreiHAND image folder {self.image_dir} does not exist")
        self.K = np.asarray(_load_json(self.root / f"{split}_K.json", "intrinsics"), np.float64)
        self.xyz = np.asarray(_load_json(self.root / f"{split}_xyz.json", "joints"), np.float32)
        n = len(self.K)
        mano_path = self.root / f"{split}_mano.json"
        self.mano = None
        if mano_path.is_file():
            self.mano = np.asarray(_load_json(mano_path, "MANO"), np.float32).reshape(n, -1)
        else:
            log.info("%s not found: samples carry no MANO parameters", mano_path)
        self.vertices = None
        if with_vertices:
            verts = _load_json(self.root / f"{split}_verts.json", "vertices")
            self.vertices = np.asarray(verts, np.float32)
        self._check_shapes(n)
        log.info("FreiHAND %s: %d hands x %d versions", split, n, len(self.versions))

    def _check_shapes(self, n: int) -> None:
        checks = [("K", self.K, (n, 3, 3)), ("xyz", self.xyz, (n, 21, 3))]
        if self.mano is not None:
            checks.append(("mano", self.mano, (n, MANO_PARAM_COUNT)))
        if self.vertices is not None:
            checks.append(("verts", self.vertices, (n, self.vertices.shape[1], 3)))
        for what, arr, shape in checks:
            if arr.shape != shape:
                raise ValueError(
                    f"{self.root}/{self.split}_{what}.json: shape {arr.shape}, "
                    f"expected {shape} (N = {n} from {self.split}_K.json)"
                )

    @property
    def num_hands(self) -> int:
        """Unique hands N (the dataset has N * len(versions) samples)."""
        return len(self.K)

    def __len__(self) -> int:
        return self.num_hands * len(self.versions)

    def image_path(self, index: int) -> Path:
        """File of sample `index`: hand index % N in version versions[index // N]."""
        version, hand = divmod(index, self.num_hands)
        number = hand + self.num_hands * VERSIONS.index(self.versions[version])
        return self.image_dir / f"{number:08d}.jpg"

    def __getitem__(self, index: int) -> HandSample:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        index %= len(self)
        hand = index % self.num_hands
        path = self.image_path(index)
        if not path.is_file():
            raise FileNotFoundError(f"FreiHAND image {path} (sample {index}) does not exist")
        keypoints_2d = project_keypoints(self.xyz[hand], self.K[hand])
        center, side = box_from_keypoints(keypoints_2d, self.rescale)
        go = hp = betas = None
        if self.mano is not None:
            go, hp = split_mano_pose(self.mano[hand, :48])
            betas = self.mano[hand, 48:58]
        return crop_hand_sample(
            read_rgb(path),
            center,
            side,
            right=True,
            keypoints_2d=keypoints_2d,
            keypoints_3d=self.xyz[hand],
            global_orient=go,
            hand_pose=hp,
            betas=betas,
            has_pose=self.mano is not None,
            intrinsics=self.K[hand],
            vertices=None if self.vertices is None else self.vertices[hand],
            name=f"freihand/{self.split}/{path.stem}",
            crop_size=self.crop_size,
        )
