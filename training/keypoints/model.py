"""`KeypointRegressor`: the front end's keypoints -> our hand's pose, shape and crop camera.

Inputs (a right hand; the service mirrors a left one first, `handtex.mirror`):
- `keypoints_2d` (B, 21, 2): the landmark network's keypoints, image pixels, OpenPose order;
- `world_landmarks` (B, 21, 3): its metric landmarks, metres, image axes (x right, y down,
  z away from the camera); any origin (they are re-centred on their mean).
Normalisation is inside the model (so inside the ONNX graph): the 2D keypoints' own box
gives `crop_center` (its centre) and `crop_size` (BBOX_RESCALE x its longer side, HaMeR's
crop around a hand box); the keypoints enter as (kp - crop_center) / (crop_size / 2), the
world landmarks centred, in decimetres. Presence is not an input: on real photos it is
0.98-1.0 for nearly every hand given a box (measured), so it carries no signal to learn.

Outputs: `global_orient` (B, 1, 3, 3) in the camera frame, `hand_pose` (B, 15, 3, 3) MANO
order, `betas` (B, 10), and `cam` (B, 3) = HaMeR's weak-perspective (s, tx, ty) *in the
virtual crop* (crop_center, crop_size): the hand at translation (tx, ty, 2 f / (256 s)),
f = FOCAL_LENGTH, projects to crop pixels f x / z + 128, i.e. to image pixels
crop_center + (f x / z) * crop_size / 256; `handtex.camera.cam_crop_to_full(cam,
crop_center, crop_size, image_size)` gives the full-image translation, as for the image
regressor. A residual MLP predicts everything as offsets from the flat hand, identity
orientation, mean shape and a typical scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from handtex.camera import BBOX_RESCALE, CROP_SIZE, FOCAL_LENGTH
from handtex.skeleton import MANO_TO_OPENPOSE, NUM_BETAS, NUM_JOINTS, NUM_KEYPOINTS
from training.hand import HandLayer
from training.hand.lbs import blend_shapes, rigid_transforms
from training.rotations import rot6d_to_matrix

WORLD_UNIT = 0.1  # metres per world-landmark feature unit (decimetres: values near 1)


@dataclass
class KeypointRegressorConfig:
    """hidden width, residual blocks, dropout; use_world: feed the world landmarks (else the
    2D keypoints alone, the ablation); init_scale: the weak-perspective s the head starts
    from (a 0.18 m hand spanning half the crop has s about 5.5)."""

    hidden: int = 512
    blocks: int = 4
    dropout: float = 0.0
    use_world: bool = True
    init_scale: float = 5.5


@dataclass
class KeypointPrediction:
    """global_orient (B, 1, 3, 3), hand_pose (B, 15, 3, 3), betas (B, 10), cam (B, 3),
    crop_center (B, 2) and crop_size (B,) image pixels."""

    global_orient: torch.Tensor
    hand_pose: torch.Tensor
    betas: torch.Tensor
    cam: torch.Tensor
    crop_center: torch.Tensor
    crop_size: torch.Tensor


def keypoint_crop(keypoints_2d: torch.Tensor, rescale: float = BBOX_RESCALE):
    """(B, 21, 2) pixels -> crop_center (B, 2), crop_size (B,): HaMeR's crop of their box."""
    lo, hi = keypoints_2d.amin(1), keypoints_2d.amax(1)
    side = (hi - lo).amax(-1).clamp_min(1.0)
    return (lo + hi) / 2.0, rescale * side


def crop_normalise(points_2d: torch.Tensor, crop_center: torch.Tensor, crop_size: torch.Tensor):
    """Image pixels (B, N, 2) -> crop units (B, N, 2), [-1, 1] over the crop."""
    return (points_2d - crop_center[:, None]) / (crop_size[:, None, None] / 2.0)


def crop_to_image(points_crop: torch.Tensor, crop_center: torch.Tensor, crop_size: torch.Tensor):
    """Crop units (B, N, 2) -> image pixels (B, N, 2)."""
    return points_crop * (crop_size[:, None, None] / 2.0) + crop_center[:, None]


def project_crop(points: torch.Tensor, cam: torch.Tensor) -> torch.Tensor:
    """Hand-frame points (B, N, 3) seen by the crop camera (B, 3) -> crop units (B, N, 2)."""
    tz = 2.0 * FOCAL_LENGTH / (CROP_SIZE * cam[:, 0:1] + 1e-9)
    xy = points[..., :2] + cam[:, None, 1:3]
    z = points[..., 2] + tz
    return FOCAL_LENGTH * xy / z[..., None] / (CROP_SIZE / 2.0)


class _Block(nn.Module):
    def __init__(self, width: int, dropout: float) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.LayerNorm(width),
            nn.Linear(width, width),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(width, width),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


class KeypointRegressor(nn.Module):
    """Residual MLP over the normalised keypoints (see the module docstring)."""

    def __init__(self, config: KeypointRegressorConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or KeypointRegressorConfig()
        n_in = NUM_KEYPOINTS * (2 + (3 if config.use_world else 0))
        self.n_out = NUM_JOINTS * 6 + NUM_BETAS + 3
        self.stem = nn.Linear(n_in, config.hidden)
        self.blocks = nn.Sequential(
            *[_Block(config.hidden, config.dropout) for _ in range(config.blocks)]
        )
        self.norm = nn.LayerNorm(config.hidden)
        self.head = nn.Linear(config.hidden, self.n_out)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        mean = torch.zeros(self.n_out)
        mean[: NUM_JOINTS * 6] = torch.tensor([1.0, 0, 0, 0, 1.0, 0]).repeat(NUM_JOINTS)
        self.register_buffer("mean_params", mean)

    def features(self, keypoints_2d: torch.Tensor, world_landmarks: torch.Tensor):
        centre, size = keypoint_crop(keypoints_2d)
        parts = [crop_normalise(keypoints_2d, centre, size).flatten(1) * 2.0]
        if self.config.use_world:
            world = world_landmarks - world_landmarks.mean(1, keepdim=True)
            parts.append((world / WORLD_UNIT).flatten(1))
        return torch.cat(parts, 1), centre, size

    def forward(
        self, keypoints_2d: torch.Tensor, world_landmarks: torch.Tensor
    ) -> KeypointPrediction:
        x, centre, size = self.features(keypoints_2d, world_landmarks)
        out = self.head(self.norm(self.blocks(self.stem(x)))) + self.mean_params
        b = out.shape[0]
        rot = rot6d_to_matrix(out[:, : NUM_JOINTS * 6].reshape(b, NUM_JOINTS, 6))
        betas = out[:, NUM_JOINTS * 6 : NUM_JOINTS * 6 + NUM_BETAS]
        raw = out[:, NUM_JOINTS * 6 + NUM_BETAS :]
        s = self.config.init_scale * torch.exp(raw[:, :1].clamp(-4.0, 4.0))
        cam = torch.cat([s, raw[:, 1:]], 1)
        return KeypointPrediction(rot[:, :1], rot[:, 1:], betas, cam, centre, size)


def hand_keypoints(layer: HandLayer, rotmats: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
    """The hand layer's 21 keypoints (B, 21, 3) without skinning every vertex (training speed).

    Same result as `layer(...).keypoints` for an asset without pose correctives (tested).
    """
    j_rest = blend_shapes(betas, layer.j_template, layer.j_shapedirs)
    joints, transforms = rigid_transforms(rotmats, j_rest, layer.parents)
    ids = layer.tip_vertex_ids
    tips_rest = blend_shapes(betas, layer.v_template[ids], layer.shapedirs[ids])
    t = torch.einsum("vj,bjrc->bvrc", layer.lbs_weights[ids], transforms)
    tips = (t[..., :3, :3] @ tips_rest[..., None])[..., 0] + t[..., :3, 3]
    return torch.cat([joints, tips], 1)[:, torch.as_tensor(MANO_TO_OPENPOSE)]


def save_keypoint_regressor(
    path, model: KeypointRegressor, asset: str, step: int, config: dict, metrics: dict | None = None
) -> None:
    """Weights + model config + asset name + provenance (`load_keypoint_regressor`)."""
    from pathlib import Path

    from training.config import to_dict

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {
            "model": model.state_dict(),
            "regressor": to_dict(model.config),
            "asset": asset,
            "step": step,
            "config": config,
            "metrics": metrics or {},
        },
        tmp,
    )
    tmp.replace(path)


def load_keypoint_regressor(path) -> tuple[KeypointRegressor, dict]:
    """(model in eval mode, the saved state's other fields) from `save_keypoint_regressor`."""
    from pathlib import Path

    from training.config import from_dict

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no keypoint regressor at {path}: run the `keypoints` stage")
    state = torch.load(path, map_location="cpu", weights_only=False)
    model = KeypointRegressor(from_dict(KeypointRegressorConfig, state["regressor"]))
    model.load_state_dict(state["model"])
    return model.eval(), {k: v for k, v in state.items() if k != "model"}
