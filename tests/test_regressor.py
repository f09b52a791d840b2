"""The regressor (tiny preset, committed asset): output contract, batch independence,
in-graph normalisation and column slice, mean parameters, 2D projection, traceability."""

import dataclasses

import numpy as np
import pytest
import torch

from handtex.camera import (
    BACKBONE_WIDTH,
    CROP_SIZE,
    FOCAL_LENGTH,
    IMAGENET_MEAN,
    IMAGENET_STD,
    backbone_columns,
    perspective_projection,
    weak_perspective_to_translation,
)
from training.models import ONNX_OUTPUT_NAMES, PRESETS, ExportableRegressor, Regressor
from training.models.regressor import get_preset, mean_camera, normalize_crop
from training.models.vit import patch_grid
from training.rotations import rot6d_to_matrix


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return Regressor("tiny").eval()


@pytest.fixture(scope="module")
def crops():
    gen = torch.Generator().manual_seed(1)
    return torch.randint(0, 256, (3, CROP_SIZE, CROP_SIZE, 3), generator=gen, dtype=torch.uint8)


def test_outputs_have_the_contract_shapes_and_dtypes(model, crops):
    with torch.no_grad():
        out = model(crops)
    v = model.hand.v_template.shape[0]
    shapes = {
        "vertices": (3, v, 3),
        "joints": (3, 21, 3),
        "keypoints_2d": (3, 21, 2),
        "cam": (3, 3),
        "global_orient": (3, 1, 3, 3),
        "hand_pose": (3, 15, 3, 3),
        "betas": (3, 10),
    }
    assert set(shapes) == set(ONNX_OUTPUT_NAMES)
    for name, tensor in zip(ONNX_OUTPUT_NAMES, out.onnx_outputs(), strict=True):
        assert tuple(tensor.shape) == shapes[name], name
        assert tensor.dtype == torch.float32, name
        assert torch.isfinite(tensor).all(), name
    assert out.cam_t.shape == (3, 3)
    rot = torch.cat([out.global_orient, out.hand_pose], 1)
    eye = torch.eye(3).expand_as(rot)
    torch.testing.assert_close(rot @ rot.transpose(-1, -2), eye, atol=1e-5, rtol=0)


def test_rows_do_not_depend_on_the_batch(model, crops):
    with torch.no_grad():
        full = model(crops).onnx_outputs()
        single = model(crops[1:2]).onnx_outputs()
    for name, a, b in zip(ONNX_OUTPUT_NAMES, full, single, strict=True):
        torch.testing.assert_close(a[1:2], b, atol=1e-5, rtol=1e-5, msg=name)


def test_normalisation_and_column_slice_match_a_manual_reference(model, crops):
    cols = backbone_columns()
    assert (cols.start, cols.stop) == (32, 224) and cols.stop - cols.start == BACKBONE_WIDTH
    x = crops.double().numpy() / 255.0
    x = (x - np.array(IMAGENET_MEAN)) / np.array(IMAGENET_STD)
    ref = torch.as_tensor(x[:, :, 32:224].transpose(0, 3, 1, 2), dtype=torch.float32)
    got = normalize_crop(crops)
    assert got.shape == (3, 3, CROP_SIZE, BACKBONE_WIDTH)
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=0)
    # the model feeds the backbone exactly this: its output equals the manual pipeline's
    with torch.no_grad():
        tokens = model.backbone.forward_tokens(ref)
        cam_ref = model.head(tokens).cam
        torch.testing.assert_close(model(crops).cam, cam_ref, atol=1e-5, rtol=0)
    # float input is RGB in [0, 1]
    torch.testing.assert_close(normalize_crop(crops.float() / 255.0), got, atol=1e-6, rtol=0)


def test_pixels_outside_the_backbone_columns_are_ignored(model, crops):
    edited = crops.clone()
    edited[:, :, :32] = 0
    edited[:, :, 224:] = 255
    with torch.no_grad():
        a, b = model(crops).cam, model(edited).cam
        inside = crops.clone()
        inside[:, :, 100:110] = 255 - inside[:, :, 100:110]
        c = model(inside).cam
    torch.testing.assert_close(a, b, atol=0, rtol=0)
    assert (a - c).abs().max() > 1e-6


def test_wrong_image_shape_is_refused(model):
    with pytest.raises(ValueError, match="RGB crops"):
        model(torch.zeros(1, 3, CROP_SIZE, CROP_SIZE, dtype=torch.uint8))


def test_backbone_token_grid_is_hamers(model):
    assert patch_grid() == (16, 12)  # 256 x 192 with ViTPose's padded patch conv
    assert model.backbone.pos_embed.shape == (1, 16 * 12, model.preset.embed_dim)


def test_zero_residuals_give_the_mean_parameters(crops):
    torch.manual_seed(2)
    model = Regressor("tiny").eval()
    with torch.no_grad():
        for layer in (model.head.dec_pose, model.head.dec_betas, model.head.dec_cam):
            layer.weight.zero_()
            layer.bias.zero_()
        out = model(crops)
    head = model.head
    mean_rot = rot6d_to_matrix(head.init_hand_pose.reshape(1, 16, 6)).expand(3, -1, -1, -1)
    torch.testing.assert_close(out.cam, head.init_cam.expand(3, -1), atol=0, rtol=0)
    torch.testing.assert_close(out.betas, head.init_betas.expand(3, -1), atol=0, rtol=0)
    torch.testing.assert_close(out.global_orient, mean_rot[:, :1])
    torch.testing.assert_close(out.hand_pose, mean_rot[:, 1:])
    # defaults: identity pose, zero betas, a camera framing the rest hand like a HaMeR crop
    torch.testing.assert_close(out.hand_pose, torch.eye(3).expand(3, 15, 3, 3))
    assert (out.betas == 0).all()
    np.testing.assert_allclose(head.init_cam[0].numpy(), mean_camera(_asset(model)), rtol=1e-6)
    span = out.keypoints_2d[0].max(0).values - out.keypoints_2d[0].min(0).values
    assert 0.25 * CROP_SIZE < span.max() < 0.55 * CROP_SIZE  # hand ~ crop / BBOX_RESCALE


def _asset(model):
    from handtex.assets import load_asset

    asset = load_asset()
    assert asset.name == model.hand.asset_name
    return asset


def test_keypoints_2d_are_the_weak_perspective_projection_of_the_joints(model, crops):
    with torch.no_grad():
        out = model(crops)
    cam_t = weak_perspective_to_translation(out.cam.double())
    torch.testing.assert_close(out.cam_t.double(), cam_t)
    ref = perspective_projection(
        out.joints.double() + cam_t[:, None], FOCAL_LENGTH, (CROP_SIZE / 2, CROP_SIZE / 2)
    )
    torch.testing.assert_close(out.keypoints_2d.double(), ref, atol=1e-3, rtol=1e-6)
    # by hand for one point: u = f X / Z + 128 with Z = 2 f / (256 s)
    s, tx, ty = out.cam[0].double()
    x, y, _ = out.joints[0, 0].double()
    z = 2 * FOCAL_LENGTH / (CROP_SIZE * s) + out.joints[0, 0, 2].double()
    u = FOCAL_LENGTH * (x + tx) / z + CROP_SIZE / 2
    v = FOCAL_LENGTH * (y + ty) / z + CROP_SIZE / 2
    np.testing.assert_allclose(out.keypoints_2d[0, 0].double().numpy(), [u, v], rtol=1e-5)


@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::torch.jit.TracerWarning")
def test_the_tiny_regressor_traces(model, crops):
    wrapped = ExportableRegressor(model).eval()
    with torch.no_grad():
        traced = torch.jit.trace(wrapped, crops[:1], check_trace=False)
        expected = wrapped(crops)
        got = traced(crops)  # traced at B=1, run at B=3: no batch size baked in
    assert len(got) == len(ONNX_OUTPUT_NAMES)
    for name, a, b in zip(ONNX_OUTPUT_NAMES, got, expected, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5, msg=name)


def test_presets():
    assert set(PRESETS) >= {"hamer-h", "default", "tiny"}
    h = PRESETS["hamer-h"]
    assert (h.embed_dim, h.depth, h.num_heads, h.mlp_ratio) == (1280, 32, 16, 4.0)
    assert (h.head_dim, h.head_depth, h.head_heads, h.head_dim_head, h.head_mlp_dim) == (
        1024,
        6,
        8,
        64,
        1024,
    )
    assert h.ief_iters == 1
    tiny = Regressor("tiny")
    assert 1e5 < tiny.num_parameters()["total"] < 1e6
    with pytest.raises(ValueError, match="unknown regressor preset"):
        get_preset("vit-huge")


def test_ief_iterations_add_the_residuals_each_pass(crops):
    torch.manual_seed(3)
    one = Regressor("tiny").eval()
    three = Regressor(dataclasses.replace(PRESETS["tiny"], ief_iters=3)).eval()
    three.load_state_dict(one.state_dict())
    with torch.no_grad():
        a, b = one(crops[:1]), three(crops[:1])
    init = one.head.init_cam
    # tiny reads the scale in log space (`HandHead` cam_scale): residuals add to log s
    torch.testing.assert_close(
        b.cam[:, 1:] - init[:, 1:], 3 * (a.cam[:, 1:] - init[:, 1:]), atol=1e-5, rtol=1e-5
    )
    log_ratio = (a.cam[:, 0] / init[:, 0]).log()
    torch.testing.assert_close(
        (b.cam[:, 0] / init[:, 0]).log(), 3 * log_ratio, atol=1e-5, rtol=1e-4
    )


def test_linear_camera_scale_is_hamers_and_log_scale_stays_positive(crops):
    torch.manual_seed(4)
    lin = Regressor(dataclasses.replace(PRESETS["tiny"], cam_scale="linear")).eval()
    log = Regressor("tiny").eval()
    log.load_state_dict(lin.state_dict())
    with torch.no_grad():
        lin.head.dec_cam.bias.fill_(0.0)
        lin.head.dec_cam.bias[0] = -100.0  # a scale residual no linear camera survives
        log.head.dec_cam.bias.copy_(lin.head.dec_cam.bias)
        a, b = lin(crops[:1]), log(crops[:1])
    assert a.cam[0, 0] < 0  # HaMeR's additive scale: the mesh flips behind the camera
    assert 0 < b.cam[0, 0] < 1e-6  # multiplicative: shrinks, never crosses zero
    with pytest.raises(ValueError, match="cam_scale"):
        Regressor(dataclasses.replace(PRESETS["tiny"], cam_scale="exp"))


def test_a_fresh_head_predicts_close_to_the_mean_parameters(crops):
    # HaMeR's read-out init (gain 0.01): training starts from the mean hand and camera
    torch.manual_seed(5)
    model = Regressor("default").eval()
    with torch.no_grad():
        out = model(crops[:2])
    init = model.head.init_cam
    assert (out.cam[:, 0] / init[:, 0] - 1).abs().max() < 0.15
    assert (out.cam[:, 1:] - init[:, 1:]).abs().max() < 0.05  # metres
    assert out.betas.abs().max() < 0.3
