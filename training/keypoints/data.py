"""Kinematic training samples: pose/shape prior -> hand layer -> camera -> noisy front end.

No rendering: a batch is a function of (seed, step) alone (`np.random.default_rng` and a
torch generator seeded from it), so a resumed run sees exactly the batches an uninterrupted
one would. Per hand: betas, an anatomically limited pose and a global rotation (uniform over
SO(3) or egocentric) from `training.synth.pose_prior`; a full-image pinhole camera and a
placement as the renderer draws them (`training.synth.engine`: image sizes, focal 0.7-1.6 x
the longer side, hand 12-60 % of the shorter side, anywhere in the frame), so the 2D
keypoints carry real perspective; then the landmark network's errors (`noise`).

What the regressor gets is exactly what the service has: `keypoints_2d` (B, 21, 2) image
pixels and `world_landmarks` (B, 21, 3) metres in the camera's axes (the front end's
"image axes"), both for a right hand. The targets are the clean truth of our asset:
rotations, betas, root-relative keypoints/vertices in the camera frame and the clean 2D
keypoints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from handtex.assets import HandAsset, load_asset
from training.hand import HandLayer
from training.keypoints.noise import NoiseConfig, corrupt, definition_offset
from training.rotations import axis_angle_to_matrix
from training.synth.engine import IMAGE_SIZES
from training.synth.pose_prior import PosePrior, sample_betas, sample_global_orient


@dataclass
class CameraConfig:
    """Full-image camera and placement (as `training.synth.engine.SynthConfig` draws them).

    target_frame: "ray" puts the 3D truth and the world landmarks in the frame of a camera
    turned to look along the ray to the hand's centre (what a crop shows, what MediaPipe's
    world landmarks are closer to, and what HaMeR's crop camera assumes); "camera" keeps
    the photo camera's frame."""

    fov_scale: list[float] = field(default_factory=lambda: [0.7, 1.6])
    hand_fraction: list[float] = field(default_factory=lambda: [0.12, 0.6])
    egocentric_prob: float = 0.35
    beta_scale: float = 1.0
    target_frame: str = "ray"


def ray_rotations(centres: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) the smallest rotations taking the optical axis +z onto the rays to
    `centres` (B, 3) (camera frame, z > 0)."""
    d = centres / centres.norm(dim=-1, keepdim=True)
    z = torch.tensor([0.0, 0.0, 1.0]).expand_as(d)
    axis = torch.cross(z, d, dim=-1)
    s = axis.norm(dim=-1, keepdim=True)
    angle = torch.atan2(s, d[:, 2:])
    return axis_angle_to_matrix(axis / s.clamp_min(1e-12) * angle)


class KinematicSampler:
    """Batches of (front-end inputs, truth) drawn from the priors; see the module docstring."""

    def __init__(
        self,
        asset: HandAsset,
        noise: NoiseConfig,
        camera: CameraConfig,
        layer: HandLayer | None = None,
        pose_neutral: str = "rest",
    ) -> None:
        """`pose_neutral`: what the prior's joint ranges are about (`PosePrior.from_asset`:
        "rest", the asset's curled rest pose, or "straight", the straight finger the fit's
        bounds are about)."""
        self.noise, self.camera = noise, camera
        self.layer = layer if layer is not None else HandLayer(asset)
        self.prior = PosePrior.from_asset(asset, neutral=pose_neutral)

    @classmethod
    def from_config(cls, data, asset: HandAsset | None = None) -> KinematicSampler:
        """The sampler of a keypoint stage's data config (`training.stages.keypoints.DataConfig`:
        its asset, noise, camera and pose neutral); `asset` overrides the config's by name."""
        asset = asset if asset is not None else load_asset(data.asset)
        return cls(asset, data.noise, data.camera, pose_neutral=data.pose_neutral)

    @torch.no_grad()
    def batch(
        self, rng: np.random.Generator, size: int, noisy: bool = True, vertices: bool = False
    ) -> dict:
        """`size` hands; `vertices` also skins the mesh (evaluation; training needs only the
        keypoints, which `hand_keypoints` gives for a fraction of the cost)."""
        from training.keypoints.model import hand_keypoints

        cam = self.camera
        betas = np.stack([sample_betas(rng, cam.beta_scale) for _ in range(size)])
        angles = np.stack([self.prior.sample_angles(rng) for _ in range(size)])
        hand_pose = self.prior.angles_to_axis_angle(angles)
        orient = np.stack([sample_global_orient(rng, cam.egocentric_prob) for _ in range(size)])
        f32 = torch.float32
        go = axis_angle_to_matrix(torch.tensor(orient, dtype=f32))[:, None]
        hp = axis_angle_to_matrix(torch.tensor(hand_pose, dtype=f32))
        bt = torch.tensor(betas, dtype=f32)
        if vertices:
            out = self.layer(go, hp, bt)
            verts, kp = out.vertices, out.keypoints  # hand frame (wrist at origin), camera axes
        else:
            verts, kp = None, hand_keypoints(self.layer, torch.cat([go, hp], 1), bt)
        mp_kp = kp + definition_offset(self.noise, go)
        # camera and placement, vectorised from SyntheticHands.place_camera
        sizes = np.asarray(IMAGE_SIZES, np.float64)[rng.integers(len(IMAGE_SIZES), size=size)]
        w, h = sizes[:, 0], sizes[:, 1]
        focal = rng.uniform(*cam.fov_scale, size) * np.maximum(w, h)
        # the hand's extent: the keypoints' box grown by the flesh around them (about 1 cm)
        kn = kp.numpy().astype(np.float64)
        lo, hi = kn.min(1) - 0.01, kn.max(1) + 0.01
        length = np.linalg.norm(hi - lo, axis=-1)
        depth = focal * length / (rng.uniform(*cam.hand_fraction, size) * np.minimum(w, h))
        half = 0.5 * length * focal / depth
        px = rng.uniform(
            np.stack([np.minimum(half, w / 2), np.minimum(half, h / 2)], 1),
            np.stack([np.maximum(w - half, w / 2), np.maximum(h - half, h / 2)], 1),
        )
        centre = np.stack(
            [(px[:, 0] - w / 2) / focal * depth, (px[:, 1] - h / 2) / focal * depth, depth], 1
        )
        cam_t = torch.tensor(centre - (hi + lo) / 2, dtype=f32)
        if cam.target_frame not in ("ray", "camera"):
            raise ValueError(f"target_frame must be 'ray' or 'camera', got {cam.target_frame!r}")
        focal_t = torch.tensor(focal, dtype=f32)[:, None, None]
        pp = torch.tensor(sizes / 2, dtype=f32)[:, None]

        def project(points: torch.Tensor) -> torch.Tensor:
            p = points + cam_t[:, None]
            return p[..., :2] / p[..., 2:] * focal_t + pp

        kp_px, mp_px = project(kp), project(mp_kp)
        if cam.target_frame == "ray":  # the 2D keypoints stay the photo's
            ray_t = ray_rotations(torch.tensor(centre, dtype=f32)).transpose(1, 2)
            go = ray_t[:, None] @ go
            kp, mp_kp = kp @ ray_t.transpose(1, 2), mp_kp @ ray_t.transpose(1, 2)
            verts = None if verts is None else verts @ ray_t.transpose(1, 2)
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        if noisy:
            in_px, in_world = corrupt(self.noise, gen, mp_px, mp_kp)
        else:
            in_px, in_world = mp_px, mp_kp
        # MediaPipe's world landmarks are hand-centred: the origin carries no information
        in_world = in_world - in_world.mean(1, keepdim=True)
        return {
            "keypoints_2d": in_px,
            "world_landmarks": in_world,
            "global_orient": go,
            "hand_pose": hp,
            "betas": bt,
            "keypoints_3d": kp,
            "vertices": verts,
            "keypoints_2d_clean": kp_px,
            "image_size": torch.tensor(sizes, dtype=f32),
            "focal": focal_t[:, 0, 0],
            "cam_t": cam_t,
        }
