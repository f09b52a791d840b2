"""`HandSample`: the one record every dataset yields (synthetic or real), numpy only.

Image-side quantities are in *crop* pixels (x right, y down, centres at +0.5) of a
CROP_SIZE crop built with `handtex.camera.crop_matrix(box_center, box_size, flip=not right)`,
so every sample shows a right hand (left hands are mirrored, as HaMeR trains).
3D quantities are in the source camera's frame (OpenCV, metres; mirrored in x for
a left hand). A crop is a 2D similarity of the image, so this frame's rotation is
also the crop's: losses use 3D keypoints root-relative, as HaMeR does. Where the
source camera is known, `intrinsics` is the crop's exact pinhole matrix (the
regressor's weak-perspective camera, f = FOCAL_LENGTH, is a separate fiction).
Missing annotations are `None` (arrays) or flagged by zero confidence (keypoints).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


@dataclass
class HandSample:
    """One hand.

    Attributes:
        image: (S, S, 3) uint8 RGB crop.
        keypoints_2d: (21, 3) float32 crop pixels + confidence, OpenPose order.
        keypoints_3d: (21, 4) float32 camera-frame metres + confidence (zeros if unknown).
        keypoint_visible: (21,) bool, False where a keypoint is occluded (by the hand itself,
            an object, or the image border); equals confidence > 0 when a source has no label.
        box_center: (2,) float32 crop centre in full-image pixels; box_size: crop side in pixels.
        image_size: (2,) float32 full image (W, H).
        right: True for a right hand (the crop is mirrored for a left one).
        global_orient: (3,) axis-angle; hand_pose: (45,) axis-angle, MANO joint order;
            betas: (10,).
        has_pose: whether global_orient and hand_pose are ground truth (HaMeR's
            `has_hand_pose`); has_betas: whether betas are (HaMeR's `has_betas`).
        cam_t: (3,) float32 translation of the hand frame in the camera frame, or None.
        intrinsics: (3, 3) float32 exact pinhole matrix of the crop, or None.
        vertices: (V, 3) float32 camera-frame vertices, or None.
        texture: (224, 224, 3) float32 in [0, 1] ground-truth UV texture, or None.
        texture_mask: (224, 224) bool valid texels of `texture`, or None.
        hand_mask: (S, S) bool pixels of the (visible) hand, or None.
        name: a stable identifier (dataset/image/index).
    """

    image: np.ndarray
    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    keypoint_visible: np.ndarray
    box_center: np.ndarray
    box_size: float
    image_size: np.ndarray
    right: bool = True
    global_orient: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    hand_pose: np.ndarray = field(default_factory=lambda: np.zeros(45, np.float32))
    betas: np.ndarray = field(default_factory=lambda: np.zeros(10, np.float32))
    has_pose: bool = False
    has_betas: bool = False
    cam_t: np.ndarray | None = None
    intrinsics: np.ndarray | None = None
    vertices: np.ndarray | None = None
    texture: np.ndarray | None = None
    texture_mask: np.ndarray | None = None
    hand_mask: np.ndarray | None = None
    name: str = ""

    def __post_init__(self) -> None:
        s = self.image.shape[0]
        if self.image.shape != (s, s, 3) or self.image.dtype != np.uint8:
            raise ValueError(
                f"{self.name}: image must be (S, S, 3) uint8, got "
                f"{self.image.shape} {self.image.dtype}"
            )
        for name, shape in (
            ("keypoints_2d", (21, 3)),
            ("keypoints_3d", (21, 4)),
            ("keypoint_visible", (21,)),
        ):
            if getattr(self, name).shape != shape:
                raise ValueError(f"{self.name}: {name} must be {shape}")

    def arrays(self) -> dict[str, np.ndarray]:
        """Every field as a numpy array (None fields left out), e.g. for a shard writer."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = np.asarray(v)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> HandSample:
        """Inverse of `arrays`."""
        kw = dict(arrays)
        for k in ("box_size",):
            kw[k] = float(kw[k])
        for k in ("right", "has_pose", "has_betas"):
            if k in kw:
                kw[k] = bool(kw[k])
        if "name" in kw:
            kw["name"] = str(kw["name"])
        return cls(**kw)
