"""handtex.runtime.pipeline on tiny ONNX models: left hands by mirroring, the camera and
keypoints, back-projection equal to handtex's, window rasterization equal to full-image
rasterization, the numpy vertex normals equal to torch's, the GLB, and what load_models and
a pipeline's slots set up."""

import io
import json
import threading
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from _service_models import tiny_model_dir
from PIL import Image
from scipy.spatial.transform import Rotation

from handtex.back_project import back_project
from handtex.camera import apply_affine, bbox_to_crop, crop_matrix, intrinsics, invert_affine
from handtex.hand_layer import matrix_to_axis_angle
from handtex.mesh import vertex_normals
from handtex.mirror import mirror_axis_angle, mirror_points, mirror_rotmat
from handtex.raster import project, rasterize
from handtex.runtime.glb import OPENCV_TO_GLTF, reconstruction_glb, split_seams
from handtex.runtime.models import LoadAwareSession, load_models
from handtex.runtime.pipeline import AMBIENT, DIFFUSE, Pipeline, Reconstruction, StageTimer
from handtex.runtime.settings import RuntimeSettings, load_pipeline
from training.render.normals import vertex_normals as vertex_normals_torch

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    return load_models(tiny_model_dir(tmp_path_factory))


@pytest.fixture(scope="module")
def photo():
    image = np.asarray(Image.open(DATA / "hand.jpg").convert("RGB"))
    bbox = np.array(json.loads((DATA / "hand.json").read_text())["bbox"])
    return image, bbox


def regressed(
    pipe: Pipeline, image: np.ndarray, side: str = "right", bbox=None, overlay: bool = True
) -> Reconstruction:
    """One hand through the image regressor and every step after it, as a door sequences
    them (`Pipeline.reconstruct_hands` without the front end)."""
    rec = pipe.regress_hand(image, side, bbox)
    small = pipe.downscale(image)
    view = pipe.render(small, rec)
    pipe.add_texture(rec, view, pipe.texture_hand(view, rec, shade=overlay))
    if overlay:
        rec.overlay = pipe.composite(small.copy(), [rec])
    return rec


def test_left_hand_is_the_mirrored_right_hand(models, photo):
    image, bbox = photo
    width = image.shape[1]
    pipe = Pipeline(models)
    left = regressed(pipe, image, "left", bbox)
    mirrored_box = np.array([width - bbox[2], bbox[1], width - bbox[0], bbox[3]])
    right = regressed(pipe, np.ascontiguousarray(image[:, ::-1]), "right", mirrored_box)
    # The regressor saw the same crop both times; mirroring its outputs back is exact.
    np.testing.assert_allclose(left.vertices, mirror_points(right.vertices), atol=1e-5)
    np.testing.assert_allclose(left.joints, mirror_points(right.joints), atol=1e-5)
    kp = right.keypoints_2d.copy()
    kp[:, 0] = width - kp[:, 0]
    np.testing.assert_allclose(left.keypoints_2d, kp, atol=1e-2)
    np.testing.assert_allclose(
        left.global_orient, mirror_axis_angle(right.global_orient), atol=1e-5
    )
    np.testing.assert_allclose(left.hand_pose, mirror_axis_angle(right.hand_pose), atol=1e-5)
    np.testing.assert_allclose(left.betas, right.betas)
    assert (left.faces == right.faces[:, [0, 2, 1]]).all()
    assert (left.faces_uv == right.faces_uv[:, [0, 2, 1]]).all()
    # Both see the same hand pixels, so both complete (nearly) the same texture.
    n_left, n_right = left.texture_samples, right.texture_samples
    assert n_left > 100 and abs(n_left - n_right) < 0.05 * n_right


def test_axis_angle_of_mirrored_rotations():
    rotations = torch.linalg.qr(torch.randn(8, 3, 3, dtype=torch.float64))[0]
    rotations = rotations * torch.det(rotations)[:, None, None]  # det +1
    r = rotations.numpy()
    np.testing.assert_allclose(
        matrix_to_axis_angle(mirror_rotmat(r)),
        mirror_axis_angle(matrix_to_axis_angle(r)),
        atol=1e-9,
    )


def test_keypoints_are_joints_through_the_camera_and_match_the_crop(models, photo):
    image, bbox = photo
    rec = Pipeline(models).regress_hand(image, "right", bbox)
    k = intrinsics(rec.focal_length[0], rec.principal_point)
    np.testing.assert_allclose(rec.keypoints_2d, project(rec.joints, k)[:, :2], atol=1e-6)
    # The regressor's own crop-pixel keypoints, carried back to the photo, agree up to the
    # weak-perspective approximation of cam_crop_to_full.
    crop = models.regress(np.zeros((1, 256, 256, 3), np.uint8))  # input-independent head
    centre, side = bbox_to_crop(bbox)
    back = apply_affine(invert_affine(crop_matrix(centre, side)), crop["keypoints_2d"][0])
    assert np.abs(back - rec.keypoints_2d).max() < 0.02 * side
    # The hand is where the box said (the tiny model predicts the framed mean hand).
    mid = rec.keypoints_2d.mean(0)
    assert bbox[0] - side / 4 < mid[0] < bbox[2] + side / 4


def test_without_a_box_the_photo_is_the_crop(models, photo):
    image, _ = photo
    rec = Pipeline(models).regress_hand(image)
    centre, side = bbox_to_crop(rec.bbox)
    np.testing.assert_allclose(centre, [320, 240])
    assert side == pytest.approx(640)


def test_samples_are_handtex_back_projection(models, photo):
    image, bbox = photo
    pipe = Pipeline(models, texture_samples=0, render_max_side=0)
    rec = pipe.regress_hand(image, "right", bbox)
    k = intrinsics(rec.focal_length[0], rec.principal_point)
    view = pipe.render_view(image, rec.vertices, rec.faces, k)
    uv, rgb = pipe.back_project(view, pipe.pixel_uv(view, rec.faces_uv))
    want = back_project(
        image, rec.vertices, rec.faces, k, rec.uvs, rec.faces_uv, erode=1, cull_backfaces=True
    )
    assert len(uv) == len(want.uv) > 500
    np.testing.assert_allclose(uv, want.uv, atol=1e-9)
    np.testing.assert_allclose(rgb, want.rgb / 255.0)
    # ... and the window's fragments are the full image's, cut out.
    x0, y0, x1, y1 = view.window
    full = rasterize(
        project(rec.vertices, k), rec.faces, image.shape[:2], near=1e-3, cull_backfaces=True
    )
    assert (full.face_id[y0:y1, x0:x1] == view.frags.face_id).all()
    assert (full.face_id >= 0).sum() == (view.frags.face_id >= 0).sum()


def test_pixel_uv_follows_the_corners_it_is_given(models, photo):
    image, bbox = photo
    pipe = Pipeline(models, render_max_side=0)
    rec = pipe.regress_hand(image, "right", bbox)
    view = pipe.render(image, rec)
    uv = pipe.pixel_uv(view, rec.faces_uv)
    assert uv.shape == (int(view.frags.mask.sum()), 2) and ((uv >= 0) & (uv <= 1)).all()
    other = rec.faces_uv[:, ::-1].copy()  # another corner order: another interpolation
    assert not np.allclose(pipe.pixel_uv(view, other), uv)
    np.testing.assert_array_equal(pipe.pixel_uv(view, rec.faces_uv), uv)


def test_the_overlay_is_the_texture_shaded_from_the_camera(models, photo):
    image, bbox = photo
    pipe = Pipeline(models, render_max_side=0, overlay_alpha=1.0)
    result = pipe.reconstruct_hands(image, "right", np.asarray(bbox, float), "one")
    rec = result.hands[0]
    shade = rec.textured.shade  # worked out while the completer ran
    k = intrinsics(rec.focal_length[0], rec.principal_point)
    fresh = pipe.render_view(image, rec.vertices, rec.faces, k)
    np.testing.assert_array_equal(shade, pipe.pixel_shade(fresh, rec.vertices, rec.faces))
    assert ((shade >= AMBIENT) & (shade <= AMBIENT + DIFFUSE + 1e-12)).all()
    # Fully opaque, the overlay's hand pixels are the texture at their UV times the shade.
    from handtex.raster import sample_texture

    colour = sample_texture(rec.texture, pipe.pixel_uv(fresh, rec.faces_uv))
    want = np.round(np.clip(colour * shade, 0.0, 1.0) * 255.0)
    drawn = result.overlay.reshape(-1, 3)[fresh.pixels]
    np.testing.assert_array_equal(drawn, want)


def test_subsampling_and_downscaling(models, photo):
    image, bbox = photo
    full = Pipeline(models, texture_samples=0, render_max_side=0)
    small = Pipeline(models, texture_samples=300, render_max_side=320)
    a = regressed(full, image, "right", bbox)
    b = regressed(small, image, "right", bbox)
    np.testing.assert_allclose(a.vertices, b.vertices)  # geometry never depends on it
    assert a.overlay.shape == (480, 640, 3) and b.overlay.shape == (240, 320, 3)
    assert b.texture_samples == 300 < a.texture_samples
    assert a.texture.shape == b.texture.shape == (224, 224, 3)
    assert 0 <= a.texture.min() and a.texture.max() <= 1
    # The overlay changed the hand's pixels only.
    changed = (a.overlay != image).any(-1)
    ys, xs = np.nonzero(changed)
    assert changed.mean() < 0.2 and bbox[0] - 60 < xs.mean() < bbox[2] + 60


def test_no_visible_pixel_gives_the_prior(models):
    texture = Pipeline(models).complete(np.zeros((0, 2)), np.zeros((0, 3)))
    assert texture.shape == (224, 224, 3) and np.isfinite(texture).all()


def test_numpy_vertex_normals_match_torch(models):
    asset = models.asset
    verts = asset.vertices.astype(np.float64) + np.random.default_rng(0).normal(0, 1e-3, (1, 3))
    want = vertex_normals_torch(
        torch.from_numpy(verts)[None], torch.from_numpy(asset.faces.astype(np.int64))
    )[0].numpy()
    np.testing.assert_allclose(vertex_normals(verts, asset.faces), want, atol=1e-12)


def test_glb_round_trip(models, photo):
    image, bbox = photo
    rec = regressed(Pipeline(models), image, "left", bbox, overlay=False)
    data = reconstruction_glb(rec.vertices, rec.faces, rec.uvs, rec.faces_uv, rec.texture)
    assert data[:4] == b"glTF"
    scene = trimesh.load(io.BytesIO(data), file_type="glb", process=False)
    (mesh,) = scene.geometry.values()
    vid, tid, faces = split_seams(rec.faces, rec.faces_uv)
    assert len(mesh.vertices) == len(vid) and (mesh.faces == faces).all()
    np.testing.assert_allclose(mesh.vertices, rec.vertices[vid] @ OPENCV_TO_GLTF.T, atol=1e-6)
    np.testing.assert_allclose(mesh.visual.uv, rec.uvs[tid], atol=1e-6)
    assert np.asarray(mesh.visual.material.baseColorTexture).shape[:2] == (224, 224)
    # Split faces index the same corners as the originals.
    np.testing.assert_array_equal(vid[faces], rec.faces)
    np.testing.assert_array_equal(tid[faces], rec.faces_uv)


class _TwoHands:
    """A front end that 'finds' two hands at known places: a far left one and a near right
    one (the tiny regressor's mean hand fills whatever box it is given)."""

    def __init__(self, hands):
        self.hands = hands

    def detect_hands(self, image, side=None, wanted=None):
        self.wanted = wanted
        return list(self.hands)

    def landmarks_in_box(self, image, bbox):
        raise AssertionError("no box was given")


def _hand(box, side, score):
    from handtex.frontend.pipeline import Hand
    from handtex.frontend.roi import bbox_to_rect

    x1, y1, x2, y2 = box
    kp = np.stack(np.meshgrid(np.linspace(x1, x2, 7), np.linspace(y1, y2, 3)), -1).reshape(21, 2)
    return Hand(
        keypoints=kp,
        landmarks=np.c_[kp, np.zeros(21)],
        world_landmarks=np.zeros((21, 3)),
        presence=0.9,
        right_score=1.0 if side == "right" else 0.0,
        side=side,
        rect=bbox_to_rect(box),
        detection_score=score,
    )


def test_all_hands_share_one_overlay_and_keep_their_sides(models, photo):
    image = np.full((240, 480, 3), 90, np.uint8)
    # The regressor's mean hand fills whatever box it gets: the halves are known.
    pipe = Pipeline(models, mesh="regressor")
    pipe.frontend = _TwoHands(
        [_hand((40, 60, 160, 180), "left", 0.9), _hand((300, 40, 460, 200), "right", 0.8)]
    )
    result = pipe.reconstruct_hands(image, "auto", None, "all")
    assert [r.side for r in result.hands] == ["left", "right"]
    changed = np.abs(result.overlay.astype(int) - image).sum(-1) > 0
    assert changed[:, :240].any() and changed[:, 240:].any()  # both hands drawn
    for rec in result.hands:  # each hand alone draws only inside its own half
        alone = pipe.composite(image.copy(), [rec])
        mine = np.abs(alone.astype(int) - image).sum(-1) > 0
        assert (changed | ~mine).all()
        half = slice(0, 240) if rec.side == "left" else slice(240, 480)
        assert mine[:, half].sum() == mine.sum()
    assert all(r.overlay is None for r in result.hands)  # shared, not per hand
    # side given: every hand takes it; hands="one": the most confident only.
    forced = pipe.reconstruct_hands(image, "right", None, "all", texture=False, overlay=False)
    assert [r.side for r in forced.hands] == ["right", "right"]
    one = pipe.reconstruct_hands(image, "auto", None, "one", texture=False, overlay=False)
    assert len(one.hands) == 1 and one.hands[0].hand.detection_score == 0.9
    assert one.hands[0].texture is None and one.overlay is None


def test_no_hand_found_is_refused_for_one_and_empty_for_all(models):
    from handtex.frontend.pipeline import FrontEndSettings
    from handtex.runtime.errors import BadInput, NoHandFound

    assert Pipeline(models).frontend.settings.tiling == "auto"
    chain = Pipeline(models, frontend=FrontEndSettings(tiling="never"))
    assert chain.frontend.settings.tiling == "never"
    pipe = Pipeline(models)
    pipe.frontend = _TwoHands([])
    image = np.zeros((50, 60, 3), np.uint8)
    assert pipe.reconstruct_hands(image, "auto", None, "all").hands == []
    assert pipe.frontend.wanted is None  # every hand: the tile passes may run
    with pytest.raises(NoHandFound, match="no hand found in the 60x50 photo"):
        pipe.reconstruct_hands(image, "auto", None, "one")
    assert pipe.frontend.wanted == 1  # one hand: no tile pass once the photo shows one
    with pytest.raises(BadInput, match="hands: expected 'one' or 'all'"):
        pipe.reconstruct_hands(image, "auto", None, "both")
    with pytest.raises(BadInput, match="side: expected 'auto', 'right' or 'left'"):
        pipe.reconstruct_hands(image, "up", None, "all")


def test_the_skin_filter_keeps_skin_texels_and_drops_background_ones(models, photo):
    from handtex.observed_texture import splat_texels
    from handtex.runtime.pipeline import OBSERVED_ERODE
    from handtex.texture_quality import skin_samples

    image, bbox = photo
    pipe = Pipeline(models)
    rec = regressed(pipe, image, "right", bbox, overlay=False)
    view_uv = pipe.pixel_uv(rec.view, rec.faces_uv)
    _, every = pipe.back_project(rec.view, view_uv)
    uv, rgb = pipe.back_project(rec.view, view_uv, OBSERVED_ERODE)
    on = ~off_skin_of(rgb, every)
    size = rec.texture.shape[0]
    colour, count = splat_texels(uv[on], rgb[on], size)
    off_colour, off_count = splat_texels(uv[~on], rgb[~on], size)
    skin, background = count > 0, (off_count > 0) & (count == 0)
    assert skin.sum() > 100 and background.sum() > 20  # the tiny model's mesh overhangs
    err_skin = np.abs(rec.texture[skin] - colour[skin] / count[skin][:, None]).mean()
    err_bg = np.abs(
        rec.texture[background] - off_colour[background] / off_count[background][:, None]
    )
    assert err_skin < 0.02 < err_bg.mean()
    assert skin_samples(every).mean() < 1.0


def off_skin_of(rgb, reference_samples):
    from handtex.texture_quality import off_skin, skin_reference

    return off_skin(rgb, skin_reference(reference_samples))


def test_texture_keeps_the_texels_the_photo_shows(models, photo):
    from handtex.observed_texture import splat_texels

    image, bbox = photo
    # the skin filter off: every texel the photo shows is kept (with it: the next test)
    kept = regressed(Pipeline(models, skin_filter=False), image, "right", bbox, overlay=False)
    raw = regressed(
        Pipeline(models, keep_observed=False, skin_filter=False),
        image,
        "right",
        bbox,
        overlay=False,
    )
    view = kept.view
    from handtex.runtime.pipeline import OBSERVED_ERODE

    pipe = Pipeline(models)
    uv, rgb = pipe.back_project(view, pipe.pixel_uv(view, kept.faces_uv), OBSERVED_ERODE)
    colour, count = splat_texels(uv, rgb, kept.texture.shape[0])
    seen = count > 0
    mean = colour[seen] / count[seen][:, None]
    assert seen.sum() > 100
    err_kept = np.abs(kept.texture[seen] - mean).mean()
    err_raw = np.abs(raw.texture[seen] - mean).mean()
    assert err_kept < 0.02 < err_raw  # the random tiny completer does not know the photo
    far = ~Pipeline(models).uv_mask  # outside the layout the completer's output is kept
    np.testing.assert_allclose(kept.texture[far], raw.texture[far])


@pytest.fixture(scope="module")
def models_with_keypoint_regressor(tmp_path_factory):
    """The tiny models plus the committed keypoint regressor (same hand asset)."""
    import shutil

    folder = tmp_path_factory.mktemp("with_keypoint_regressor")
    for path in tiny_model_dir(tmp_path_factory).glob("*.onnx"):
        shutil.copy(path, folder / path.name)
    shutil.copy(Path(__file__).parents[1] / "models" / "keypoint_regressor.onnx", folder)
    return load_models(folder)


@pytest.mark.parametrize("start", ["landmarks", "keypoint_regressor"])
@pytest.mark.parametrize("side", ["right", "left"])
def test_fitted_mesh_meets_the_front_end_keypoints(
    models, models_with_keypoint_regressor, side, start
):
    """HANDTEX_MESH=fit: a hand whose keypoints and world landmarks come from our own hand
    layer (a left hand: the right one mirrored in the photo) is fitted to within a pixel,
    started from the landmarks or from the keypoint regressor (left: on the mirrored hand)."""
    from handtex.runtime.pipeline import StageTimer

    models = models_with_keypoint_regressor if start == "keypoint_regressor" else models
    from handtex.camera import full_image_focal
    from handtex.frontend.pipeline import Hand
    from handtex.frontend.roi import bbox_to_rect
    from handtex.hand_layer import forward
    from handtex.pose_prior import PosePrior

    width, height = 640, 480
    rng = np.random.default_rng(3)
    prior = PosePrior.from_asset(models.asset)
    pose = prior.angles_to_rotmats(prior.sample_angles(rng))
    orient = Rotation.from_euler("xyz", [170, 10, 20], degrees=True).as_matrix()
    out = forward(models.asset, orient, pose, np.zeros(10))
    focal = float(
        full_image_focal(np.array([width, height], float), models.focal_length, models.crop_size)
    )
    k = intrinsics(focal, (width / 2, height / 2))
    joints = out.keypoints + np.array([0.0, 0.0, focal * 0.2 / 150])  # ~150 px across
    uv = joints @ k.T
    uv = uv[:, :2] / uv[:, 2:]
    world = joints - joints.mean(0)
    if side == "left":
        uv[:, 0] = width - uv[:, 0]
        world[:, 0] = -world[:, 0]
    box = np.concatenate([uv.min(0), uv.max(0)])
    hand = Hand(
        keypoints=uv,
        landmarks=np.c_[uv, np.zeros(21)],
        world_landmarks=world,
        presence=0.99,
        right_score=float(side == "right"),
        side=side,
        rect=bbox_to_rect(box),
    )
    timer = StageTimer()
    pipe = Pipeline(models)
    rec = pipe.place_hand(np.zeros((height, width, 3), np.uint8), hand, side, timer=timer)
    assert ("keypoint_regressor" in timer.ms) == (start == "keypoint_regressor")
    assert np.abs(rec.keypoints_2d - uv).max() < 1.0
    assert rec.fit.residual_px_after < 0.5 and rec.side == side
    if start == "keypoint_regressor":  # its start is already near the hand, for either side
        init = pipe.keypoint_init(hand, side, (width, height), focal)
        assert abs(init.translation[2] - joints[0, 2]) < 0.25 * joints[0, 2]
        wrist = k @ init.translation  # the model's wrist is at its origin
        side_px = np.ptp(uv, axis=0).max()
        assert np.linalg.norm(wrist[:2] / wrist[2] - uv[0]) < 0.2 * side_px
    assert rec.vertices[:, 2].min() > 0  # in front of the camera


def test_the_albedo_is_the_texture_with_the_seen_lighting_divided_out(models, photo):
    from handtex.lighting import shading_map

    image, bbox = photo
    pipe = Pipeline(models, skin_filter=False, grazing_cos=0.0)  # the samples below are its own
    if pipe.surface is None:
        pytest.skip("the tiny completer's texture is not the asset's UV layout")
    rec = pipe.regress_hand(image, "right", bbox)
    view = pipe.render(pipe.downscale(image), rec)
    plain = pipe.texture_hand(view, rec)
    done = pipe.texture_hand(view, rec, albedo=True)
    # Asking for the albedo does not change the texture.
    np.testing.assert_array_equal(done.texture, plain.texture)
    assert plain.albedo is None and plain.lighting is None
    assert done.albedo.shape == done.texture.shape and done.lighting.samples > 0
    # In a texel the photo covers, albedo x shading is the texture (its seen colours, each
    # de-lit by the texel's own normal); where nothing was seen, both are the completer's.
    from handtex.observed_texture import splat_texels

    uv, rgb = pipe.back_project(view, pipe.pixel_uv(view, rec.faces_uv))
    inner = pipe.inner_samples(view)
    _, confidence = pipe.observed_texels(uv[inner], rgb[inner])
    _, count = splat_texels(uv[inner], rgb[inner], confidence.shape[0])
    normals = pipe.surface.texel_normals(rec.vertices, rec.faces)
    relit = np.clip(done.albedo * shading_map(done.lighting, normals)[..., None], 0, 1)
    seen = (confidence == 1.0) & (count > 0) & (done.albedo < 1.0).all(-1)
    assert seen.sum() > 100
    np.testing.assert_allclose(relit[seen], done.texture[seen], atol=1e-4)
    unseen = confidence == 0.0
    np.testing.assert_allclose(done.albedo[unseen], done.texture[unseen], atol=1e-6)
    assert done.samples == plain.samples


def test_facing_is_the_cosine_between_the_surface_and_its_ray(models):
    from types import SimpleNamespace

    from handtex.camera import intrinsics

    pipe = Pipeline(models)
    k = intrinsics(500.0, (64.0, 64.0))
    square = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float64) * 0.05
    faces = np.array([[0, 2, 1], [0, 3, 2]])  # wound so that the normal faces the camera
    image = np.zeros((128, 128, 3), np.uint8)
    for degrees in (0.0, 60.0):
        t = np.radians(degrees)
        rot = np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])
        verts = square @ rot.T + [0, 0, 0.5]
        view = pipe.render_view(image, verts, faces, k)
        cos = pipe.facing(view, SimpleNamespace(vertices=verts, faces=faces))
        assert len(cos) > 100
        # off the optical axis a ray leans a few degrees: the cosine moves a little
        np.testing.assert_allclose(np.median(cos), np.cos(t), atol=0.02)


def test_samples_seen_at_grazing_angles_are_dropped(models, photo):
    from handtex.runtime.pipeline import GRAZING_COS

    image, bbox = photo
    pipe = Pipeline(models, skin_filter=False, texture_samples=0)  # 0: every sample
    rec = pipe.regress_hand(image, "right", bbox)
    view = pipe.render(pipe.downscale(image), rec)
    cos = pipe.facing(view, rec)
    uv, _ = pipe.back_project(view, pipe.pixel_uv(view, rec.faces_uv))
    assert cos.shape == (len(uv),) and cos.max() > 0.9
    grazing = cos < GRAZING_COS
    assert 0 < grazing.sum() < 0.5 * len(cos)
    assert pipe.texture_hand(view, rec).samples == (~grazing).sum()
    everything = Pipeline(models, skin_filter=False, texture_samples=0, grazing_cos=0.0)
    assert everything.texture_hand(view, rec).samples == len(uv)


def test_the_fit_meets_the_crops_fused_and_corrected_world_landmarks(models, tmp_path):
    from handtex.fit_correction import fuse_world_landmarks, load_fit_correction

    # A model folder without fit_correction.npz: fused, centred, no offsets.
    pipe = Pipeline(models)
    assert pipe.fit_correction.world_matrix is None and pipe.fitter.offsets is None
    rng = np.random.default_rng(0)
    crops = rng.normal(0, 0.03, (1, 21, 3)) + rng.normal(0, 0.002, (6, 21, 3))
    hand = type("H", (), {})()
    hand.world_landmarks, hand.crop_world = crops[3], crops
    hand.crop_presence = np.linspace(0.6, 0.99, 6)
    hand.landmarks = hand.crop_landmarks = None  # a correction without screen_depth reads none
    np.testing.assert_allclose(
        pipe.fit_world(hand, "right"), fuse_world_landmarks(crops, hand.crop_presence)
    )
    hand.crop_world = hand.crop_presence = None  # a caller's hand without its crops
    np.testing.assert_allclose(
        pipe.fit_world(hand, "left"), crops[3] - crops[3].mean(0), atol=1e-12
    )
    # The committed corrections belong to the default asset and reach the fitter.
    shipped = load_fit_correction(Path(__file__).parents[1] / "models", models.asset.sha256)
    assert shipped.world_matrix.shape == (64, 63) and shipped.definition_offsets.shape == (21, 3)
    pipe = Pipeline(models, fit_correction=shipped)
    np.testing.assert_array_equal(pipe.fitter.offsets, shipped.definition_offsets)
    fixed = pipe.fit_world(hand, "right")
    np.testing.assert_allclose(fixed, shipped.correct_world(crops[3]))


def test_load_models_gives_what_it_is_asked_for(tmp_path_factory):
    folder = tiny_model_dir(tmp_path_factory)
    plain = load_models(folder)
    assert plain.spinning == "never" and not plain.frontend.landmark_halves
    assert not isinstance(plain.completer_session, LoadAwareSession)
    # split_crops reaches the front end (it once stopped at load_models' signature)
    asked = load_models(folder, threads=2, split_crops=True, spinning="alone")
    assert len(asked.frontend.landmark_halves) == 2
    for session in (
        asked.completer_session,
        asked.frontend.palm_session,
        asked.frontend.landmark_session,
    ):
        assert isinstance(session, LoadAwareSession) and session.traffic is asked.traffic
    assert asked.describe()["spinning"] == "alone"
    # the image regressor spins only when requests make their meshes with it
    assert not isinstance(asked.regressor_session, LoadAwareSession)
    regressing = load_models(folder, threads=2, spinning="alone", runs_regressor=True)
    assert isinstance(regressing.regressor_session, LoadAwareSession)
    for mesh, twin in (("fit", False), ("regressor", True)):
        settings = RuntimeSettings(model_dir=folder, threads=2, spinning="alone", mesh=mesh)
        pipe = load_pipeline(settings)
        assert pipe.mesh == mesh
        assert isinstance(pipe.models.regressor_session, LoadAwareSession) is twin
    with pytest.raises(ValueError, match="spinning"):
        load_models(folder, spinning="sometimes")


def test_a_pipeline_slot_counts_its_request_as_computing(models):
    pipe, inside, leave = Pipeline(models, concurrency=2), threading.Event(), threading.Event()

    def other_request():
        with pipe.slot(StageTimer()):
            inside.set()
            leave.wait(5)

    thread = threading.Thread(target=other_request)
    thread.start()
    assert inside.wait(5)
    assert models.traffic.alone  # the other request alone
    with pipe.slot(StageTimer()):
        assert not models.traffic.alone
    leave.set()
    thread.join(5)
    assert models.traffic.alone


def test_the_completion_is_the_same_begun_early_or_by_a_caller_s_completer(models):
    # complete_samples begins its own graph's run before the helper jobs (`start_complete`);
    # the texture is the one a caller's `complete` (the same graph) gives
    pipe = Pipeline(models)
    rng = np.random.default_rng(4)
    uv, rgb = rng.uniform(0.2, 0.8, (900, 2)), rng.uniform(0.3, 0.7, (900, 3))
    own = pipe.complete_samples(uv, rgb, seed=1)
    called = pipe.complete_samples(uv, rgb, seed=1, complete=pipe.complete)
    np.testing.assert_array_equal(own.raw, called.raw)
    np.testing.assert_array_equal(own.texture, called.texture)
    assert np.array_equal(
        pipe.start_complete(uv[:50], rgb[:50])(), pipe.complete(uv[:50], rgb[:50])
    )
