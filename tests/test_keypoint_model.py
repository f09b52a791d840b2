"""The keypoint regressor's model: normalisation, camera, fast keypoints, outputs."""

from __future__ import annotations

import numpy as np
import torch

from handtex.camera import (
    BBOX_RESCALE,
    CROP_SIZE,
    FOCAL_LENGTH,
    cam_crop_to_full,
    perspective_projection,
)
from training.hand import HandLayer
from training.keypoints.model import (
    KeypointRegressor,
    KeypointRegressorConfig,
    crop_normalise,
    crop_to_image,
    hand_keypoints,
    keypoint_crop,
    load_keypoint_regressor,
    project_crop,
    save_keypoint_regressor,
)
from training.rotations import axis_angle_to_matrix


def _inputs(b: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    kp = 300 + 50 * torch.randn(b, 21, 2, generator=g)
    world = 0.03 * torch.randn(b, 21, 3, generator=g)
    return kp, world


def test_hand_keypoints_match_the_layer():
    layer = HandLayer()
    g = torch.Generator().manual_seed(1)
    rot = axis_angle_to_matrix(0.4 * torch.randn(4, 16, 3, generator=g))
    betas = torch.randn(4, 10, generator=g)
    full = layer(rot[:, :1], rot[:, 1:], betas).keypoints
    assert torch.allclose(hand_keypoints(layer, rot, betas), full, atol=1e-6)


def test_crop_is_hamers_box_crop_and_round_trips():
    kp, _ = _inputs()
    centre, size = keypoint_crop(kp)
    lo, hi = kp.amin(1), kp.amax(1)
    assert torch.allclose(centre, (lo + hi) / 2)
    assert torch.allclose(size, BBOX_RESCALE * (hi - lo).amax(-1))
    norm = crop_normalise(kp, centre, size)
    assert norm.abs().max() <= 1.0 / BBOX_RESCALE + 1e-6  # the box fills half the crop
    assert torch.allclose(crop_to_image(norm, centre, size), kp, atol=1e-4)


def test_crop_camera_agrees_with_cam_crop_to_full_at_the_crop_focal():
    """With the full-image focal f * crop_size / 256, `cam_crop_to_full` + a pinhole puts a
    point at the hand's origin depth exactly where the crop camera does."""
    cam = torch.tensor([[6.0, 0.01, -0.02]])
    centre, size = torch.tensor([[410.0, 250.0]]), torch.tensor([180.0])
    pts = torch.tensor([[[0.03, -0.05, 0.0], [0.0, 0.0, 0.0]]])
    via_crop = crop_to_image(project_crop(pts, cam), centre, size)[0].numpy()
    image = np.array([640.0, 480.0])
    focal = FOCAL_LENGTH / CROP_SIZE * 180.0
    t = cam_crop_to_full(cam[0].double().numpy(), centre[0].double().numpy(), 180.0, image, focal)
    full = perspective_projection(pts[0].double().numpy() + t, focal, image / 2)
    np.testing.assert_allclose(via_crop, full, atol=1e-3)


def test_untrained_model_is_the_flat_mean_hand():
    model = KeypointRegressor(KeypointRegressorConfig(hidden=32, blocks=1)).eval()
    kp, world = _inputs()
    p = model(kp, world)
    eye = torch.eye(3).expand(3, 15, 3, 3)
    assert torch.allclose(p.hand_pose, eye, atol=1e-6)
    assert torch.allclose(p.global_orient[:, 0], eye[:, 0], atol=1e-6)
    assert torch.all(p.betas == 0)
    assert torch.allclose(p.cam[:, 0], torch.full((3,), 5.5))
    assert p.crop_size.shape == (3,) and p.crop_center.shape == (3, 2)


def test_world_origin_does_not_matter_and_ablation_ignores_world():
    torch.manual_seed(0)
    model = KeypointRegressor(KeypointRegressorConfig(hidden=32, blocks=1))
    torch.nn.init.normal_(model.head.weight, std=0.1)
    model.eval()
    kp, world = _inputs()
    a = model(kp, world).hand_pose
    assert torch.allclose(a, model(kp, world + torch.tensor([0.1, -0.3, 0.5])).hand_pose, atol=1e-4)
    assert not torch.allclose(a, model(kp, world * 1.5).hand_pose, atol=1e-2)
    two_d = KeypointRegressor(KeypointRegressorConfig(hidden=32, blocks=1, use_world=False))
    torch.nn.init.normal_(two_d.head.weight, std=0.1)
    assert torch.equal(two_d(kp, world).betas, two_d(kp, 2 * world).betas)


def test_save_and_load(tmp_path):
    model = KeypointRegressor(KeypointRegressorConfig(hidden=16, blocks=1))
    torch.nn.init.normal_(model.head.weight, std=0.1)
    path = tmp_path / "kp.pt"
    save_keypoint_regressor(path, model, "anny_right", 7, {"x": 1}, {"m": 2.0})
    loaded, state = load_keypoint_regressor(path)
    kp, world = _inputs()
    assert torch.equal(loaded(kp, world).betas, model.eval()(kp, world).betas)
    assert state["step"] == 7 and state["asset"] == "anny_right" and state["metrics"] == {"m": 2.0}
