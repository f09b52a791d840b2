"""The render-only forearm: Anny's lower arm glued to the posed hand at the wrist ring.

`Forearm.load(asset)` reads `handtex/assets/anny_forearm.npz` (built by
`python -m training.synth.build_forearm`, provenance inside). Its faces index
[hand vertices | own vertices]: the seam is made of the hand's own wrist-ring vertices, so it
follows the posed hand exactly. The own vertices move rigidly with the wrist joint, scaled
with the hand's size, and the wrist bends (flexion about the thumb-side axis, deviation about
the palm normal) with a weight that grows from 0 at the ring to 1 at `BEND_RAMP` along the
arm, like skin over a wrist.

The arm is textured from its own small map, placed beside the hand's UV texture in one atlas
at render time (`atlas`), so the hand's texture, UVs and masks stay exactly the asset's:
the arm's colour is the hand's skin at the wrist, lighter on the palm side, with
low-frequency blotches, and sometimes a sleeve from some distance up the arm. Keypoints,
visibility and the hand mask remain the hand's alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from handtex.assets import HandAsset
from handtex.assets.format import ASSET_DIR
from training.synth.background import smooth_noise

FOREARM_FILE = ASSET_DIR / "anny_forearm.npz"
BEND_RAMP = 0.05  # m along the arm over which the wrist bend takes over from the hand
FLEXION_STD, FLEXION_MAX = np.radians(25.0), np.radians(60.0)
DEVIATION_STD, DEVIATION_MAX = np.radians(10.0), np.radians(25.0)
SLEEVE_PROB = 0.35
ARM_TEXTURE = 224  # side of the arm's map (the atlas is hand | arm, 224 x 448)


def arm_coordinates(points: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) asset-frame points -> distance along the arm's `axis` (N,) and angle about it
    from the palm side (N,), radians (the palm normal is the asset's +y)."""
    axial = points @ axis
    radial = points - axial[:, None] * axis
    palm = np.array([0.0, 1.0, 0.0]) - axis * axis[1]
    palm /= np.linalg.norm(palm)
    return axial, np.arctan2(radial @ np.cross(axis, palm), radial @ palm)


@dataclass
class ForearmPose:
    """Per-sample draws: wrist bend (3, 3) rotation of the arm in the hand's frame, sleeve
    start along the arm (m, inf for none) and colour (3,)."""

    bend: np.ndarray
    sleeve_from: float
    sleeve_rgb: np.ndarray


class Forearm:
    """The forearm mesh for one hand asset (see the module docstring).

    Attributes:
        vertices: (Va, 3) own rest vertices, asset frame; faces: (Fa, 3) long into
            [hand vertices | own vertices]; uvs: (V + Va, 2) every combined vertex's
            coordinate in the arm's map (u along the arm, v = palm side 0 .. back 1).
    """

    def __init__(self, data: dict, asset: HandAsset):
        n_hand = int(data["num_hand_vertices"])
        if n_hand != asset.num_vertices:
            raise ValueError(
                f"forearm built for {n_hand} hand vertices, asset has {asset.num_vertices}"
            )
        self.num_hand_vertices = n_hand
        self.vertices = torch.as_tensor(np.asarray(data["vertices"], np.float32))
        self.faces = torch.as_tensor(np.asarray(data["faces"], np.int64))
        axis = np.asarray(data["axis"], np.float64)
        self.axis = axis  # (3,) unit, asset frame: from the wrist up the arm
        axial, around = arm_coordinates(
            np.concatenate([asset.vertices, np.asarray(data["vertices"])]).astype(np.float64),
            axis,
        )
        length = float(axial.max())
        u = np.clip(axial / length, 0.0, 1.0)
        v = 0.5 - 0.5 * np.cos(around)  # continuous all round: no seam in the arm's map
        self.uvs = torch.as_tensor(np.stack([u, v], 1), dtype=torch.float32)
        self.axial = axial[n_hand:].astype(np.float32)
        ramp = np.clip(self.axial / BEND_RAMP, 0.0, 1.0)
        self.bend_weight = torch.as_tensor(ramp * ramp * (3 - 2 * ramp), dtype=torch.float32)
        self.length = length
        self.provenance = str(data.get("provenance", ""))
        seam = np.unique(self.faces.numpy()[self.faces.numpy() < n_hand])
        self.seam = torch.as_tensor(seam)
        corner = np.isin(asset.faces, seam)
        self.seam_uvs = asset.uvs[asset.faces_uv[corner]]  # (N, 2) the ring's UV corners
        ring = asset.vertices[seam]
        self._seam_radius = float(np.linalg.norm(ring - ring.mean(0), axis=1).mean())

    @classmethod
    def load(cls, asset: HandAsset, path=FOREARM_FILE) -> Forearm:
        with np.load(path) as data:
            return cls({k: data[k] for k in data.files}, asset)

    def sample(self, rng: np.random.Generator) -> ForearmPose:
        """The per-sample draws (fixed count and order)."""
        flex = np.clip(rng.normal(0.0, FLEXION_STD), -FLEXION_MAX, FLEXION_MAX)
        dev = np.clip(rng.normal(0.0, DEVIATION_STD), -DEVIATION_MAX, DEVIATION_MAX)
        bend = Rotation.from_rotvec([0.0, 0.0, flex]) * Rotation.from_rotvec([0.0, dev, 0.0])
        sleeve = rng.random() < SLEEVE_PROB
        start = rng.uniform(0.03, 0.2)
        grey = rng.uniform(0.05, 0.9)
        rgb = np.clip(grey + rng.normal(0.0, 0.15, 3) * rng.uniform(0, 1), 0.0, 1.0)
        return ForearmPose(bend.as_matrix(), start if sleeve else np.inf, rgb)

    def pose(self, hand_vertices: torch.Tensor, wrist: torch.Tensor, pose: ForearmPose):
        """Own vertices in the hand's frame of reference.

        Args:
            hand_vertices: (V, 3) the posed hand (same frame as `wrist`).
            wrist: (4, 4) the wrist joint's transform (rest asset frame -> that frame).
        Returns:
            (Va, 3) own vertices, to be appended to the hand's.
        """
        rot, shift = wrist[:3, :3], wrist[:3, 3]
        # The hand's size: the seam ring's radius, taken back into the rest frame.
        ring = (hand_vertices[self.seam] - shift) @ rot
        scale = (ring - ring.mean(0)).norm(dim=1).mean() / self._seam_radius
        bent = self.vertices @ torch.as_tensor(pose.bend, dtype=torch.float32).T
        w = self.bend_weight[:, None]
        rest = scale * ((1 - w) * self.vertices + w * bent)
        return rest @ rot.T + shift

    def wrist_colour(self, hand_texture: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(3,) the hand's median skin colour on the valid texels (`mask` (H, W)) nearest its
        wrist ring's UV corners, of the (H, W, 3) map."""
        h, w = hand_texture.shape[:2]
        rows, cols = np.nonzero(mask)
        target = np.stack([self.seam_uvs[:, 0] * w, (1.0 - self.seam_uvs[:, 1]) * h], 1)
        d = (cols[None] + 0.5 - target[:, :1]) ** 2 + (rows[None] + 0.5 - target[:, 1:]) ** 2
        nearest = d.argmin(1)  # texels off the mask are 0 (black): take the nearest valid one
        return np.median(hand_texture[rows[nearest], cols[nearest]], 0)

    def texture(
        self, rng: np.random.Generator, wrist_rgb: np.ndarray, pose: ForearmPose
    ) -> np.ndarray:
        """(ARM_TEXTURE, ARM_TEXTURE, 3) the arm's map: the wrist's skin colour `wrist_rgb`
        (3,), a little lighter on the palm side, blotched, and the sleeve if drawn."""
        s = ARM_TEXTURE
        v = 1.0 - (np.arange(s) + 0.5) / s  # texture row r holds v = 1 - (r + 0.5) / s
        palm_side = (1.0 - v)[:, None, None]  # v = 0 is the palm side
        blotch = smooth_noise(rng, s, int(rng.integers(3, 7)), 1) - 0.5
        fine = smooth_noise(rng, s, 40, 1) - 0.5
        rgb = wrist_rgb * (1.0 + 0.08 * (palm_side - 0.5)) * (1.0 + 0.10 * blotch + 0.04 * fine)
        along = (np.arange(s) + 0.5) / s * self.length  # column c: this far up the arm (m)
        sleeve = (along >= pose.sleeve_from)[None, :, None]
        cloth = pose.sleeve_rgb * (1.0 + 0.15 * fine)
        return np.clip(np.where(sleeve, cloth, rgb), 0.0, 1.0).astype(np.float32)
