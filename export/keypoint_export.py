"""ONNX export of the keypoint regressor (`training.keypoints`): `keypoint_regressor.onnx`.

The service's default mesh regressor on real photos: it reads what the MediaPipe front end
(`handtex.frontend.pipeline.Hand`) gives, not an image. Contract (B dynamic, float32):

inputs (a *right* hand: for a left hand mirror first, `handtex.mirror`: keypoints x -> W - x,
world landmarks x -> -x; then un-mirror every output)
    `keypoints_2d` (B, 21, 2) the landmark keypoints, image pixels (x right, y down, pixel
        centres at +0.5), OpenPose order (`Hand.keypoints`);
    `world_landmarks` (B, 21, 3) metres, image axes (x right, y down, z away from the
        camera), any origin (`Hand.world_landmarks`).
outputs
    `vertices` (B, V, 3), `joints` (B, 21, 3) OpenPose keypoints of the mesh: hand frame
        (wrist at the origin) in the camera's axes, not translated, metres;
    `keypoints_2d_mesh` (B, 21, 2) those joints projected by the crop camera and mapped to
        image pixels by the crop's similarity (ONNX names must differ from the inputs');
    `cam` (B, 3) HaMeR's weak perspective (s, tx, ty) for the virtual crop below, f =
        FOCAL_LENGTH at CROP_SIZE pixels: crop translation (tx, ty, 2 f / (CROP_SIZE s));
    `crop_center` (B, 2), `crop_size` (B,) image pixels: the virtual crop, the keypoints'
        box centre and 2.0 x its longer side; `handtex.camera.cam_crop_to_full(cam,
        crop_center, crop_size, (W, H))` is the full-image translation for HaMeR's
        full-image camera (focal `full_image_focal`, principal point the image centre),
        which projects the joints to within a few pixels of `keypoints_2d_mesh` (HaMeR's
        crop-to-full approximation);
    `global_orient` (B, 1, 3, 3) camera frame, `hand_pose` (B, 15, 3, 3) MANO joint order,
        `betas` (B, 10).
Metadata (`handtex.*`): model name, the contract, asset name and sha256, crop size, focal,
crop rescale, the noise model and provenance (config, step, metrics, commit).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from export.onnx_export import DEFAULT_OPSET, VERTEX_FRAME, _common_metadata, _export
from handtex.camera import BBOX_RESCALE, CROP_SIZE, FOCAL_LENGTH
from training.hand import HandLayer
from training.keypoints.model import KeypointRegressor, crop_to_image, project_crop

KEYPOINT_REGRESSOR_FILE = "keypoint_regressor.onnx"
INPUT_NAMES = ("keypoints_2d", "world_landmarks")
ONNX_OUTPUT_NAMES = (
    "vertices",
    "joints",
    "keypoints_2d_mesh",
    "cam",
    "crop_center",
    "crop_size",
    "global_orient",
    "hand_pose",
    "betas",
)
PARITY_ATOL = {
    "vertices": 1e-5,
    "joints": 1e-5,
    "keypoints_2d_mesh": 1e-2,
    "cam": 1e-4,
    "crop_center": 1e-3,
    "crop_size": 1e-3,
    "global_orient": 1e-4,
    "hand_pose": 1e-4,
    "betas": 1e-4,
}


class KeypointRegressorGraph(nn.Module):
    """Regressor + hand layer + projection: the exported function (module docstring)."""

    def __init__(self, model: KeypointRegressor, layer: HandLayer) -> None:
        super().__init__()
        self.model, self.layer = model.eval(), layer.eval()

    def forward(self, keypoints_2d: torch.Tensor, world_landmarks: torch.Tensor):
        p = self.model(keypoints_2d, world_landmarks)
        out = self.layer(p.global_orient, p.hand_pose, p.betas)
        kp2d = crop_to_image(project_crop(out.keypoints, p.cam), p.crop_center, p.crop_size)
        return (
            out.vertices,
            out.keypoints,
            kp2d,
            p.cam,
            p.crop_center,
            p.crop_size,
            p.global_orient,
            p.hand_pose,
            p.betas,
        )


def keypoint_regressor_metadata(
    model: KeypointRegressor, asset, prov: dict | None = None, noise: dict | None = None
) -> dict[str, str]:
    from training.config import to_dict

    meta = {
        "handtex.model": "keypoint_regressor",
        "handtex.inputs": "keypoints_2d float32 (B, 21, 2) image pixels, OpenPose order; "
        "world_landmarks float32 (B, 21, 3) metres, image axes; a right "
        "hand (mirror a left one: x -> W - x and x -> -x)",
        "handtex.outputs": json.dumps(list(ONNX_OUTPUT_NAMES)),
        "handtex.output_frames": VERTEX_FRAME.replace("crop_size", "256") + "; keypoints_2d_mesh:"
        " image pixels through the virtual crop camera; crop_center, crop_size: image pixels, "
        "the virtual crop (keypoint box centre, 2.0 x its longer side) that cam lives in: "
        "cam_crop_to_full(cam, crop_center, crop_size, image_size)",
        "handtex.crop_size": str(CROP_SIZE),
        "handtex.focal_length": repr(float(FOCAL_LENGTH)),
        "handtex.crop_rescale": repr(float(BBOX_RESCALE)),
        "handtex.asset_name": asset.name,
        "handtex.asset_sha256": asset.sha256,
        "handtex.num_vertices": str(int(asset.vertices.shape[0])),
        "handtex.units": "metres",
        "handtex.regressor_config": json.dumps(to_dict(model.config), sort_keys=True),
        "handtex.noise_model": json.dumps(noise or {}, sort_keys=True),
    }
    return {**meta, **_common_metadata(prov)}


def example_inputs(batch: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Plausible float32 inputs: keypoints (B, 21, 2) around a box, world landmarks (B, 21, 3)."""
    rng = np.random.default_rng(seed)
    centre = rng.uniform(100, 500, (batch, 1, 2))
    kp = centre + rng.normal(0, 40, (batch, 21, 2))
    world = rng.normal(0, 0.03, (batch, 21, 3))
    return kp.astype(np.float32), world.astype(np.float32)


def export_keypoint_regressor(
    model: KeypointRegressor,
    path: str | Path,
    asset,
    prov: dict | None = None,
    opset: int = DEFAULT_OPSET,
    noise: dict | None = None,
) -> Path:
    """Export `model` with `asset`'s hand layer to `path` (the module docstring's contract)."""
    graph = KeypointRegressorGraph(model, HandLayer(asset)).eval()
    args = tuple(torch.from_numpy(a) for a in example_inputs(2))
    axes = {n: {0: "B"} for n in INPUT_NAMES + ONNX_OUTPUT_NAMES}
    v = int(asset.vertices.shape[0])
    shapes = {
        "vertices": ["B", v, 3],
        "joints": ["B", 21, 3],
        "keypoints_2d_mesh": ["B", 21, 2],
        "cam": ["B", 3],
        "crop_center": ["B", 2],
        "crop_size": ["B"],
        "global_orient": ["B", 1, 3, 3],
        "hand_pose": ["B", 15, 3, 3],
        "betas": ["B", 10],
    }
    meta = keypoint_regressor_metadata(model, asset, prov, noise)
    return _export(
        graph, args, Path(path), INPUT_NAMES, ONNX_OUTPUT_NAMES, axes, meta, opset, shapes
    )


def keypoint_regressor_parity(
    model: KeypointRegressor, asset, onnx_path: str | Path, batches=(1, 5), check: bool = True
) -> dict[str, float]:
    """Max abs difference per output, onnxruntime against torch, for each B in `batches`."""
    from export.parity import ParityError, _check, session

    sess = session(onnx_path)
    graph = KeypointRegressorGraph(model, HandLayer(asset)).eval()
    worst = dict.fromkeys(ONNX_OUTPUT_NAMES, 0.0)
    for b in batches:
        kp, world = example_inputs(b, seed=100 + b)
        got = sess.run(list(ONNX_OUTPUT_NAMES), {"keypoints_2d": kp, "world_landmarks": world})
        with torch.no_grad():
            want = graph(torch.from_numpy(kp), torch.from_numpy(world))
        for name, g, w in zip(ONNX_OUTPUT_NAMES, got, want, strict=True):
            if g.shape != tuple(w.shape):
                raise ParityError(f"{name}: onnx shape {g.shape} != torch {tuple(w.shape)}")
            worst[name] = max(worst[name], float(np.abs(g - w.numpy()).max()))
    if check:
        _check(worst, PARITY_ATOL, "keypoint regressor")
    return worst


def export_keypoint_regressor_checkpoint(
    checkpoint: Path, out: Path, metrics: dict | None, opset: int, parity: bool
) -> dict:
    """`save_keypoint_regressor`'s file -> `out/keypoint_regressor.onnx` (+ parity)."""
    from export.onnx_export import provenance
    from handtex.assets.format import load_asset
    from training.keypoints.model import load_keypoint_regressor

    model, state = load_keypoint_regressor(checkpoint)
    asset = load_asset(state["asset"])
    config = state.get("config") or {}
    prov = provenance(checkpoint, config, metrics or state.get("metrics"), state.get("step"))
    noise = (config.get("data") or {}).get("noise")
    path = export_keypoint_regressor(
        model, out / KEYPOINT_REGRESSOR_FILE, asset, prov, opset, noise
    )
    row = {"model": "keypoint_regressor", "path": str(path)}
    if parity:
        row["parity"] = keypoint_regressor_parity(model, asset, path)
    return row
