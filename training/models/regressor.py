"""`Regressor` (BaseNet, HaMeR's architecture): a hand crop -> MANO-compatible pose, shape,
camera and the posed mesh, with the hand layer inside.

Pipeline: (B, 256, 256, 3) RGB crop (uint8 0-255, or float 0-1) -> the backbone
columns (`handtex.camera.backbone_columns`, HaMeR's unnamed `32:-32`) -> ImageNet
normalisation -> ViT token map -> one-query transformer-decoder head -> 6D rotations,
betas and weak-perspective camera (mean parameters + residuals) -> `HandLayer`.

Frames. `vertices` and `joints` are in the hand model's native frame with the crop
camera's axes (OpenCV: x right, y down, z forward), *not* translated: like HaMeR's
`pred_vertices`, they sit at the origin and `cam_t` = (tx, ty, 2 f / (256 s)) places
them in the crop camera (`handtex.camera.weak_perspective_to_translation`). We keep
the translation out of the vertices because tz is tens of metres at f = 5000, where a
float32 ulp is ~4e-6 m: adding it would spend the 1e-5 m ONNX parity budget on rounding.
`keypoints_2d` are crop pixels (x right, y down, centres at +0.5) of `joints + cam_t`
through f = FOCAL_LENGTH and principal point (128, 128).
The native frame is the asset's own, wrist at the origin, except for assets built from
MANO (`handtex.assets.build_mano`), which record `mano_wrist_offset`: there the offset is
added back (`native_frame=True`, the default), so outputs are MANO's and a camera
predicted by an imported HaMeR checkpoint (which refers to MANO's frame) projects the
mesh where HaMeR would.

Presets (`PRESETS`): `hamer-h` (ViT-H/16 + HaMeR's head; loads official checkpoints via
`training.models.hamer_checkpoint`), `default` (small, for CPU serving) and `tiny`
(tests). The forward is traceable (no data-dependent control flow, no in-place ops);
`ExportableRegressor` gives the ONNX output tuple of ARCHITECTURE.md section 7.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from handtex.assets import HandAsset, load_asset
from handtex.camera import (
    BBOX_RESCALE,
    CROP_SIZE,
    FOCAL_LENGTH,
    IMAGENET_MEAN,
    IMAGENET_STD,
    backbone_columns,
    perspective_projection,
    weak_perspective_to_translation,
)
from handtex.onnx_format import REGRESSOR_INPUT_NAME, REGRESSOR_OUTPUT_NAMES
from handtex.skeleton import NUM_JOINTS
from training.hand import HandLayer
from training.models.head import HandHead, identity_rot6d
from training.models.vit import ViT
from training.rotations import rot6d_to_matrix

__all__ = [
    "ONNX_INPUT_NAME",
    "ONNX_OUTPUT_NAMES",
    "PRESETS",
    "CropNormalizer",
    "ExportableRegressor",
    "Regressor",
    "RegressorOutput",
    "RegressorPreset",
    "get_preset",
    "mean_camera",
    "normalize_crop",
    "with_sizes",
]

log = logging.getLogger(__name__)

UINT8_MAX = 255.0
PRINCIPAL_POINT = (CROP_SIZE / 2.0, CROP_SIZE / 2.0)  # crop centre, continuous pixel coords
MANO_OFFSET_KEY = "mano_wrist_offset"  # HandAsset.provenance key written by build_mano
ONNX_INPUT_NAME = REGRESSOR_INPUT_NAME  # the ONNX contract, shared with the runtime
ONNX_OUTPUT_NAMES = REGRESSOR_OUTPUT_NAMES


@dataclass(frozen=True)
class RegressorPreset:
    """Sizes of one regressor: ViT backbone and decoder head.

    Attributes:
        embed_dim, depth, num_heads, mlp_ratio: ViT width, blocks, heads, MLP ratio.
        head_dim, head_depth, head_heads, head_dim_head, head_mlp_dim: decoder width,
            layers, heads, per-head width, MLP width (context width = embed_dim).
        ief_iters: HaMeR's IEF passes. drop_path: stochastic depth (training only).
        cam_scale: how the head reads the camera scale residual (`HandHead`): "linear"
            (HaMeR's, for its checkpoints) or "log" (trains from scratch much faster).
    """

    name: str
    embed_dim: int
    depth: int
    num_heads: int
    head_dim: int
    head_depth: int
    head_heads: int
    head_dim_head: int
    head_mlp_dim: int
    mlp_ratio: float = 4.0
    ief_iters: int = 1
    drop_path: float = 0.0
    cam_scale: str = "linear"


PRESETS: dict[str, RegressorPreset] = {
    # HaMeR: ViT-H/16 (1280-d, 32 blocks, 16 heads, mlp 4, drop path 0.55) and its
    # MANO_HEAD.TRANSFORMER_DECODER (dim 1024, depth 6, heads 8, dim_head 64, mlp_dim 1024).
    "hamer-h": RegressorPreset(
        "hamer-h",
        embed_dim=1280,
        depth=32,
        num_heads=16,
        head_dim=1024,
        head_depth=6,
        head_heads=8,
        head_dim_head=64,
        head_mlp_dim=1024,
        drop_path=0.55,
    ),
    # CPU serving, sized for >= 30 crops/s in onnxruntime on the 2-core dev CPU: torch
    # eager (2 threads, idle machine) ran it at ~36-40 crops/s at B=1 and ~52 at B=8;
    # the next sizes up (320-d x 8, 384-d x 6, ~12M params) fell to ~30 and under at B=1.
    "default": RegressorPreset(
        "default",
        embed_dim=256,
        depth=8,
        num_heads=4,
        head_dim=256,
        head_depth=2,
        head_heads=8,
        head_dim_head=32,
        head_mlp_dim=512,
        drop_path=0.1,
        cam_scale="log",
    ),
    # Tests: a few hundred thousand parameters, same layout.
    "tiny": RegressorPreset(
        "tiny",
        embed_dim=64,
        depth=2,
        num_heads=4,
        head_dim=64,
        head_depth=2,
        head_heads=4,
        head_dim_head=16,
        head_mlp_dim=128,
        cam_scale="log",
    ),
}


def get_preset(preset: str | RegressorPreset) -> RegressorPreset:
    """A preset by name (`PRESETS`), or the given one."""
    if isinstance(preset, RegressorPreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"unknown regressor preset {preset!r}; known: {sorted(PRESETS)}")
    return PRESETS[preset]


def normalize_crop(
    image: torch.Tensor, mean: torch.Tensor | None = None, std: torch.Tensor | None = None
) -> torch.Tensor:
    """RGB crops (B, 256, 256, 3), uint8 0-255 or float 0-1 -> backbone input (B, 3, 256, 192).

    Keeps the backbone columns, then applies ImageNet mean/std (what HaMeR's data
    pipeline does before its `x[:, :, :, 32:-32]`; the order does not change values).
    `mean` / `std` (3,) default to IMAGENET_MEAN / IMAGENET_STD.
    """
    # Shapes are static per graph: skip the check while tracing rather than bake it in.
    if not torch.jit.is_tracing() and (
        image.dim() != 4 or tuple(image.shape[1:]) != (CROP_SIZE, CROP_SIZE, 3)
    ):
        raise ValueError(
            f"expected RGB crops (B, {CROP_SIZE}, {CROP_SIZE}, 3), got {tuple(image.shape)}"
        )
    x = image[:, :, backbone_columns()]
    if image.dtype == torch.uint8:  # the dtype is fixed per graph: traceable
        x = x.float() / UINT8_MAX
    mean = torch.tensor(IMAGENET_MEAN) if mean is None else mean
    std = torch.tensor(IMAGENET_STD) if std is None else std
    return ((x - mean.to(x)) / std.to(x)).permute(0, 3, 1, 2)


class CropNormalizer(nn.Module):
    """`normalize_crop` with ImageNet mean/std as (non-persistent) buffers, so a traced or
    exported graph holds them as constants and they follow `.to(device)`."""

    def __init__(self):
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD), persistent=False)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 256, 256, 3) uint8 / float 0-1 -> (B, 3, 256, 192)."""
        return normalize_crop(image, self.mean, self.std)


def mean_camera(asset: HandAsset, offset: np.ndarray | None = None) -> np.ndarray:
    """(3,) weak-perspective camera that frames the asset's rest hand as a HaMeR crop does.

    HaMeR's crop side is BBOX_RESCALE x the hand box, so a hand spans CROP_SIZE /
    BBOX_RESCALE pixels; a mesh of extent e metres spans e * s * CROP_SIZE / 2 pixels,
    hence s = 2 / (BBOX_RESCALE * e). (tx, ty) centre the rest hand's box.
    """
    v = asset.vertices + (0.0 if offset is None else offset)
    lo, hi = v.min(0), v.max(0)
    extent = float((hi - lo)[:2].max())
    scale = 2.0 / (BBOX_RESCALE * extent)
    centre = (lo + hi)[:2] / 2.0
    return np.array([scale, -centre[0], -centre[1]], np.float32)


@dataclass
class RegressorOutput:
    """What the regressor predicts for B crops (native hand frame, crop camera axes).

    Attributes:
        vertices: (B, V, 3) posed mesh, metres, untranslated (add cam_t for the camera).
        joints: (B, 21, 3) OpenPose keypoints, same frame.
        keypoints_2d: (B, 21, 2) crop pixels of joints + cam_t.
        cam: (B, 3) weak perspective (s, tx, ty); cam_t: (B, 3) its translation.
        global_orient: (B, 1, 3, 3); hand_pose: (B, 15, 3, 3), MANO joint order.
        betas: (B, 10).
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    keypoints_2d: torch.Tensor
    cam: torch.Tensor
    cam_t: torch.Tensor
    global_orient: torch.Tensor
    hand_pose: torch.Tensor
    betas: torch.Tensor

    def onnx_outputs(self) -> tuple[torch.Tensor, ...]:
        """The tensors named by ONNX_OUTPUT_NAMES, in that order."""
        return tuple(getattr(self, name) for name in ONNX_OUTPUT_NAMES)


class Regressor(nn.Module):
    """BaseNet: RGB crop -> `RegressorOutput`.

    Args:
        preset: a `PRESETS` name or a `RegressorPreset`.
        asset: the hand asset (name, path or HandAsset; the default Anny hand if None).
        native_frame: add a MANO asset's `mano_wrist_offset` back (see the module doc);
            no effect on assets without one.
    """

    def __init__(
        self,
        preset: str | RegressorPreset = "default",
        asset: HandAsset | str | None = None,
        native_frame: bool = True,
    ):
        super().__init__()
        self.preset = get_preset(preset)
        asset = load_asset() if asset is None else asset
        asset = load_asset(asset) if isinstance(asset, str) else asset
        p = self.preset
        offset = np.zeros(3)
        if native_frame and MANO_OFFSET_KEY in asset.provenance:
            offset = np.asarray(asset.provenance[MANO_OFFSET_KEY], np.float64).reshape(3)
            log.info("regressor outputs in MANO's frame: asset + offset %s m", offset.tolist())
        self.register_buffer("frame_offset", torch.as_tensor(offset, dtype=torch.float32))
        self.normalize = CropNormalizer()
        self.backbone = ViT(p.embed_dim, p.depth, p.num_heads, p.mlp_ratio, drop_path=p.drop_path)
        self.head = HandHead(
            context_dim=p.embed_dim,
            dim=p.head_dim,
            depth=p.head_depth,
            heads=p.head_heads,
            dim_head=p.head_dim_head,
            mlp_dim=p.head_mlp_dim,
            ief_iters=p.ief_iters,
            cam_scale=p.cam_scale,
            init_rot6d=identity_rot6d(),
            init_cam=torch.as_tensor(mean_camera(asset, offset)),
        )
        self.hand = HandLayer(asset)

    def forward(self, image: torch.Tensor) -> RegressorOutput:
        """Crops (B, 256, 256, 3) uint8 / float 0-1 RGB -> `RegressorOutput`."""
        tokens = self.backbone.forward_tokens(self.normalize(image))  # (B, N, D)
        pred = self.head(tokens)
        b = tokens.shape[0]
        rotmats = rot6d_to_matrix(pred.rot6d).reshape(b, NUM_JOINTS, 3, 3)
        global_orient, hand_pose = rotmats[:, :1], rotmats[:, 1:]
        hand = self.hand(global_orient, hand_pose, pred.betas)
        vertices = hand.vertices + self.frame_offset
        joints = hand.keypoints + self.frame_offset
        cam_t = weak_perspective_to_translation(pred.cam)
        keypoints_2d = perspective_projection(
            joints + cam_t[:, None], FOCAL_LENGTH, PRINCIPAL_POINT
        )
        return RegressorOutput(
            vertices=vertices,
            joints=joints,
            keypoints_2d=keypoints_2d,
            cam=pred.cam,
            cam_t=cam_t,
            global_orient=global_orient,
            hand_pose=hand_pose,
            betas=pred.betas,
        )

    def num_parameters(self) -> dict[str, int]:
        """Trainable parameter counts: backbone, head, total."""
        return {"backbone": _count(self.backbone), "head": _count(self.head), "total": _count(self)}


def _count(module: nn.Module) -> int:
    return sum(t.numel() for t in module.parameters())


class ExportableRegressor(nn.Module):
    """Wraps a `Regressor` so forward returns the ONNX contract's tuple (ONNX_OUTPUT_NAMES)."""

    def __init__(self, regressor: Regressor):
        super().__init__()
        self.regressor = regressor

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return self.regressor(image).onnx_outputs()


def with_sizes(preset: str | RegressorPreset, **sizes) -> RegressorPreset:
    """A preset with some sizes replaced (e.g. `hamer-h`'s layout at tiny width for tests)."""
    return dataclasses.replace(get_preset(preset), **sizes)
