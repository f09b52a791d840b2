"""HaMeR's evaluation `.npz` files (HInt NEWDAYS/VISOR/Ego4D all/vis/occ, FreiHAND, HO3D).

One file lists N hands; images live under an image root (HaMeR's
`hamer/configs/datasets_eval.yaml` pairs each DATASET_FILE with an IMG_DIR).
Keys, as HaMeR's `ImageDataset` reads them (verified in
`hamer/datasets/image_dataset.py`): `imgname` (N,) paths relative to the image root
(str or bytes); `center` (N, 2); `scale` (N,) or (N, 2), box = 200 * scale pixels;
optional `right` (N,) (default: all right), `hand_keypoints_2d` (N, 21, 3) full-image
pixels + confidence (default: zeros), `hand_keypoints_3d` (N, 21, 4), `hand_pose`
(N, 48) with `has_hand_pose` (N,), `betas` (N, 10) with `has_betas` (N,) (a value
without its flag is ignored, as HaMeR does), `personid`, `extra_info` (object array
of dicts). Crop side = rescale * 200 * max(scale) with rescale 2.0, HaMeR's
`ImageDataset` default that `eval.py` keeps; no aspect expansion on this path.

Visibility: HInt marks occlusion by splitting a test set into `_vis`/`_occ` files and
the confidence says which keypoints a file scores, so `keypoint_visible` is conf > 0
unless the file carries one of VISIBILITY_KEYS (N, 21) (our extension, not HaMeR's).
Object arrays (`extra_info`, sometimes `imgname`) are read with the restricted
unpickler, never `allow_pickle=True`. Images are read with the EXIF orientation
applied, as HaMeR's `cv2.imread` does.
"""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from handtex.assets.safe_pickle import SafeUnpickler, UnsafePickleError, to_plain_arrays
from handtex.camera import BBOX_RESCALE, CROP_SIZE
from training.data.crop import box_from_center_scale, crop_hand_sample, read_rgb, split_mano_pose
from training.data.sample import HandSample

log = logging.getLogger(__name__)

REQUIRED_KEYS = ("imgname", "center", "scale")
VISIBILITY_KEYS = ("keypoint_visible", "hand_keypoints_visible")


def _read_object_member(archive: zipfile.ZipFile, member: str, where: str) -> np.ndarray:
    """An object-dtype .npy inside a zip: skip its header, restricted-unpickle the array."""
    with archive.open(member) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            np.lib.format.read_array_header_1_0(fh)
        else:
            np.lib.format.read_array_header_2_0(fh)
        try:
            return np.asarray(to_plain_arrays(SafeUnpickler(fh).load()))
        except UnsafePickleError as err:
            raise UnsafePickleError(f"{where}: {err}") from err


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of an .npz; object arrays go through the restricted unpickler.

    Raises FileNotFoundError for a missing file, UnsafePickleError for an array whose
    pickle names code.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"evaluation file {path} does not exist")
    out: dict[str, np.ndarray] = {}
    with np.load(path, allow_pickle=False) as npz, zipfile.ZipFile(path) as archive:
        for key in npz.files:
            try:
                out[key] = npz[key]
            except ValueError:  # object array: numpy would need pickle
                out[key] = _read_object_member(archive, f"{key}.npy", f"{path}[{key!r}]")
    return out


def _flags(data: dict[str, np.ndarray], value_key: str, flag_key: str, n: int) -> np.ndarray:
    if value_key in data and flag_key in data:
        return np.asarray(data[flag_key], np.float64).reshape(n) > 0
    return np.zeros(n, bool)


class HamerEvalDataset:
    """A HaMeR evaluation `.npz` as an indexable dataset of `HandSample`s.

    Args:
        npz_path: the `.npz` file; image_root: folder its `imgname`s are relative to.
        rescale: crop side / (200 * max(scale)); HaMeR evaluates with 2.0.
        crop_size: side of the output crops.
    """

    def __init__(
        self,
        npz_path: str | Path,
        image_root: str | Path,
        rescale: float = BBOX_RESCALE,
        crop_size: int = CROP_SIZE,
    ) -> None:
        self.npz_path = Path(npz_path)
        self.image_root = Path(image_root)
        if not self.image_root.is_dir():
            raise FileNotFoundError(
                f"image root {self.image_root} (for {self.npz_path}) is not a folder"
            )
        self.rescale = rescale
        self.crop_size = crop_size
        data = load_npz(self.npz_path)
        missing = [k for k in REQUIRED_KEYS if k not in data]
        if missing:
            raise KeyError(f"{self.npz_path} lacks {missing} (has {sorted(data)})")
        self.imgname = [_text(v) for v in np.asarray(data["imgname"]).reshape(-1)]
        n = len(self.imgname)
        self.center = np.asarray(data["center"], np.float32).reshape(n, 2)
        self.scale = np.asarray(data["scale"], np.float32).reshape(n, -1)
        self.right = np.asarray(data.get("right", np.ones(n)), np.float64).reshape(n) > 0
        self.keypoints_2d = np.asarray(
            data.get("hand_keypoints_2d", np.zeros((n, 21, 3))), np.float32
        )
        self.keypoints_3d = data.get("hand_keypoints_3d")
        self.has_pose = _flags(data, "hand_pose", "has_hand_pose", n)
        self.has_betas = _flags(data, "betas", "has_betas", n)
        self.hand_pose = data.get("hand_pose")
        self.betas = data.get("betas")
        self.personid = np.asarray(data.get("personid", np.zeros(n)), np.int64).reshape(n)
        self.extra_info = data.get("extra_info")
        vis_key = next((k for k in VISIBILITY_KEYS if k in data), None)
        self.visible = None if vis_key is None else np.asarray(data[vis_key], bool).reshape(n, 21)
        for key, arr in (("hand_keypoints_2d", self.keypoints_2d), ("scale", self.scale)):
            if len(arr) != n:
                raise ValueError(f"{self.npz_path}: {key} has {len(arr)} rows, imgname has {n}")
        log.info("%s: %d hands under %s", self.npz_path.name, n, self.image_root)

    def __len__(self) -> int:
        return len(self.imgname)

    def image_path(self, index: int) -> Path:
        return self.image_root / self.imgname[index]

    def __getitem__(self, index: int) -> HandSample:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} hands")
        index %= len(self)
        path = self.image_path(index)
        if not path.is_file():
            raise FileNotFoundError(
                f"image {path} (imgname[{index}] of {self.npz_path}) does not exist"
            )
        center, side = box_from_center_scale(self.center[index], self.scale[index], self.rescale)
        go = hp = betas = None
        if self.has_pose[index]:
            go, hp = split_mano_pose(self.hand_pose[index])
        if self.has_betas[index]:
            betas = self.betas[index]
        return crop_hand_sample(
            read_rgb(path, exif_transpose=True),
            center,
            side,
            right=bool(self.right[index]),
            keypoints_2d=self.keypoints_2d[index],
            keypoints_3d=None if self.keypoints_3d is None else self.keypoints_3d[index],
            keypoint_visible=None if self.visible is None else self.visible[index],
            global_orient=go,
            hand_pose=hp,
            betas=betas,
            has_pose=bool(self.has_pose[index]),
            has_betas=bool(self.has_betas[index]),
            name=f"{self.npz_path.stem}/{self.imgname[index]}/{index}",
            crop_size=self.crop_size,
        )

    def info(self, index: int) -> dict[str, Any]:
        """What HandSample has no field for: `imgname`, `personid`, `extra_info`."""
        extra = {} if self.extra_info is None else self.extra_info[index]
        return {
            "imgname": self.imgname[index],
            "personid": int(self.personid[index]),
            "extra_info": extra,
        }


def _text(value: Any) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


__all__ = ["HamerEvalDataset", "VISIBILITY_KEYS", "load_npz"]
