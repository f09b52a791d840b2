"""`SyntheticHands`: rendered right hands with full ground truth, deterministic per (seed, index).

Per sample: a shape and an anatomically limited pose (`pose_prior`, in a mix of natural
poses), a procedural skin texture (`skin`), a full-image pinhole camera placed the way people
photograph hands (`views`), a HaMeR-style crop around the projected keypoints (jittered),
then the textured hand and its render-only forearm (`forearm`) rendered straight into the
256x256 crop through the crop's exact intrinsics (`K_crop = A K`), lit by an environment and
a key light with soft shadows (`lighting`), over a photo-like or abstract background
(`background`), with optional held objects (`held_objects`: 3D meshes in the grasp or in
front, rasterized with the hand) and image-space occluders in front, then through a phone
camera's blur, noise and JPEG (`camera_effects`). Ground truth: keypoints 2D/3D with
visibility, vertices, pose, betas, camera, the UV texture and its mask, the hand mask (the
hand's pixels, not the forearm's or an object's). `SynthConfig`'s defaults are the
realistic renders; `presets` names the measured steps from the plain engine ("baseline")
to them.

Keypoint visibility: a keypoint is visible when it lies in the crop, no occluder
covers it, and the surface seen at its pixel belongs to it: the face there is
skinned mostly to the keypoint's joint or a neighbouring one and lies within
`SELF_OCCLUSION_DEPTH` in front of it (joints are inside the hand, fingertips
on its surface). A held object is in the z-buffer with the hand: where its face is seen the
keypoint is occluded, whether the object is in front of the keypoint's surface or around it.

Determinism: every random draw comes from `np.random.default_rng([seed, index])`
(a held object's from its own stream, `[seed, index, HELD_OBJECT_STREAM]`), and torch
runs single-threaded inside `__getitem__`, so a sample's bytes do not
depend on the process, the order, or the number of workers.
"""

from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy import ndimage

from handtex import raster
from handtex.assets import HandAsset, load_asset
from handtex.camera import BBOX_RESCALE, CROP_SIZE, crop_matrix
from handtex.pose_prior import PosePrior, check_neutral, sample_betas, sample_global_orient
from handtex.skeleton import MANO_PARENTS, MANO_TO_OPENPOSE
from training.data.sample import HandSample
from training.data.shards import dequantize_texture, quantize_texture
from training.hand import HandLayer
from training.render import antialias, edge_neighbours, interpolate, project, rasterize, texture
from training.render.normals import vertex_normals
from training.synth.background import BackgroundSource
from training.synth.camera_effects import CameraEffects, apply_camera
from training.synth.forearm import Forearm
from training.synth.held_objects import HeldObject, draw_held_object
from training.synth.lighting import (
    LightingModel,
    draw_light,
    drop_shadow,
    metering_gain,
    shade,
    shadow_mask,
    surface_points,
)
from training.synth.occluders import Occluder, sample_occluder
from training.synth.skin import SkinTextureModel
from training.synth.views import photo_view

# How far in front of a keypoint the visible surface may be and still be "its" surface (m).
SELF_OCCLUSION_DEPTH = {"joint": 0.03, "tip": 0.012}
ATLAS_MARGIN = 0.01  # of the atlas width between the hand's and the arm's maps (no bleeding)
IMAGE_SIZES = ((640, 480), (480, 640), (512, 512), (1280, 720), (720, 1280))
# The held object's rng is its own ([seed, index, this]): turning objects on or changing their
# rate leaves every other draw of a sample, and so the hand, its light and background, as is.
HELD_OBJECT_STREAM = 7


@dataclass
class SynthConfig:
    """What the engine draws. Ranges are (low, high), uniform unless stated.

    The defaults are the realistic renders (since 2026-12-15): photo camera placements, the
    forearm, seam-filled textures, the lighting model, photo-like backgrounds, photo rates
    of gloves/tattoos/paint, camera effects, photo framing, a pose mix of natural poses and
    mostly third-person views, each step measured by `python -m bench realism`
    (bench/results/realism.md).
    `training.synth.presets.preset("baseline")` gives the engine as it was before them,
    byte for byte.

    Attributes:
        count: dataset length.
        crop_size: side of the rendered crop (HaMeR: 256).
        fov_scale: focal length as a multiple of the full image's longer side.
        hand_fraction: hand length (wrist to middle tip) over the image's shorter side.
        box_rescale: crop side over the keypoint box's longer side (HaMeR: 2.0), jittered by
            `box_scale_jitter` (multiplicative) and `box_shift_jitter` (fraction of the side).
        occluder_prob: chance of at least one occluder; a second one with half that chance.
        background_folder: optional user photos for backgrounds.
        noise_std: per-pixel Gaussian noise (0-1 units), drawn in [0, noise_std].
        view: "uniform" (any rotation, or egocentric) or "photo" (`views.photo_view`: palm,
            back or side, not from the wrist cut; egocentric with `egocentric_prob`).
        forearm: render Anny's forearm glued to the wrist (`forearm`; render-only: the
            keypoints, the hand mask and the texture stay the hand's).
        seam_fill: render with the texture's empty texels filled from the nearest valid one,
            so UV seams and the wrist ring do not show as dark lines (the sample's texture
            and mask stay as drawn).
        pose_mode_probs: the pose prior's mix of (uniform in the joint limits, grasp, open
            hand); None keeps `PosePrior`'s own.
        pose_neutral: what the prior's joint ranges are about and its open hand's centre:
            "rest" (the asset's curled rest pose, every committed model's data) or
            "straight" (the straight finger; `handtex.pose_prior`).
        skin_corner_cases: overrides of `skin.CORNER_CASE_RATES` (gloves, tattoos, paint...).
        photo_like_backgrounds: share of procedural rooms, desks and outdoor scenes
            (`background.photo_like`) among the backgrounds.
        lighting: environment, key light with soft shadow, skin wrap and sheen, drop shadow
            (`lighting.LightingModel`); None keeps `ambient` + one `diffuse` light.
        camera: a phone camera's blur, exposure, noise and JPEG (`camera_effects`), in place
            of the plain Gaussian `noise_std`; None keeps the plain noise.
        held_object_prob: chance of a 3D object (cup, phone, ball, pen: `held_objects`) with
            the hand, rasterized with it: what it hides is occluded in the labels and off the
            hand mask. held_object_front: the share of those between the camera and the hand
            instead of in its grasp.
    """

    count: int = 10000
    crop_size: int = CROP_SIZE
    fov_scale: tuple[float, float] = (0.7, 1.6)
    hand_fraction: tuple[float, float] = (0.3, 1.0)
    box_rescale: float = BBOX_RESCALE
    box_scale_jitter: tuple[float, float] = (0.85, 1.2)
    box_shift_jitter: float = 0.06
    occluder_prob: float = 0.35
    egocentric_prob: float = 0.05
    background_folder: str | None = None
    ambient: tuple[float, float] = (0.45, 0.85)
    diffuse: tuple[float, float] = (0.2, 0.6)
    noise_std: float = 0.02
    view: str = "photo"
    forearm: bool = True
    seam_fill: bool = True
    pose_mode_probs: tuple[float, float, float] | None = (0.0, 0.6, 0.4)
    pose_neutral: str = "rest"
    skin_corner_cases: dict[str, float] | None = field(
        default_factory=lambda: {"glove": 0.015, "tattoo": 0.015, "paint": 0.01}
    )
    photo_like_backgrounds: float = 0.8
    lighting: LightingModel | None = LightingModel()
    camera: CameraEffects | None = CameraEffects()
    held_object_prob: float = 0.0
    held_object_front: float = 0.25
    asset: str = "anny_right"
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_neutral(self.pose_neutral, "pose_neutral")


@dataclass
class _Scene:
    betas: np.ndarray
    hand_pose: np.ndarray
    global_orient: np.ndarray
    texture: np.ndarray
    texture_mask: np.ndarray
    vertices: torch.Tensor  # (1, V, 3) camera frame
    keypoints_3d: np.ndarray  # (21, 3) camera frame
    k_full: np.ndarray
    cam_t: np.ndarray
    image_size: tuple[int, int]
    centre: np.ndarray
    side: float
    arm: tuple[torch.Tensor, np.ndarray] | None = None  # (1, Va, 3) camera frame, its map


@dataclass
class FullImage:
    """A synthetic photo: image (H, W, 3) uint8, hand `bbox` (4,) x1 y1 x2 y2 from the
    keypoints, keypoints_2d (21, 2) / keypoint_visible (21,) in image pixels, keypoints_3d
    (21, 3) and vertices (V, 3) in the camera frame, intrinsics (3, 3), and the jittered
    crop (crop_center, crop_size) that the crop sample of the same index used, and the
    hand's global rotation (3,) axis-angle in the camera frame."""

    image: np.ndarray
    bbox: np.ndarray
    keypoints_2d: np.ndarray
    keypoint_visible: np.ndarray
    keypoints_3d: np.ndarray
    vertices: np.ndarray
    intrinsics: np.ndarray
    crop_center: np.ndarray
    crop_size: float
    global_orient: np.ndarray | None = None


@contextlib.contextmanager
def single_thread():
    """Run torch on one thread (bitwise reproducible CPU reductions), then restore."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def face_joints(asset: HandAsset) -> np.ndarray:
    """(F,) the joint each face is skinned to most (mean weight of its corners)."""
    return asset.lbs_weights[asset.faces].mean(1).argmax(1)


def keypoint_neighbourhoods() -> list[set[int]]:
    """For each OpenPose keypoint, the MANO joints whose faces count as its own surface."""
    children = {j: {c for c, p in enumerate(MANO_PARENTS) if p == j} for j in range(16)}
    out = []
    for k, src in enumerate(MANO_TO_OPENPOSE):
        if src >= 16:  # a fingertip: the distal segment, owned by the finger's last joint
            last = int(MANO_TO_OPENPOSE[k - 1])
            out.append({last})
        else:
            j = int(src)
            near = {j} | children[j] | ({int(MANO_PARENTS[j])} if j else set())
            out.append(near)
    return out


class SyntheticHands:
    """Indexable synthetic dataset; `ds[i]` is a `HandSample`, the same bytes every time."""

    def __init__(self, config: SynthConfig | None = None, seed: int = 0):
        self.config = config or SynthConfig()
        self.seed = seed
        self.asset = load_asset(self.config.asset)
        self.layer = HandLayer(self.asset)
        self.faces = self.layer.faces
        self.neighbours = edge_neighbours(self.faces)
        self.prior = PosePrior.from_asset(self.asset, neutral=self.config.pose_neutral)
        if self.config.pose_mode_probs is not None:
            self.prior = dataclasses.replace(self.prior, mode_probs=self.config.pose_mode_probs)
        self.skin = SkinTextureModel(self.asset, self.config.skin_corner_cases)
        self.backgrounds = BackgroundSource(
            self.config.background_folder, photo_like_prob=self.config.photo_like_backgrounds
        )
        self.face_joint = torch.as_tensor(face_joints(self.asset))
        self.neighbourhoods = keypoint_neighbourhoods()
        self.uv_corners = torch.as_tensor(self.asset.uvs)[
            torch.as_tensor(self.asset.faces_uv, dtype=torch.long)
        ][None]
        self.num_hand_faces = int(self.faces.shape[0])
        # Nearest valid texel of every texel (the mask is the asset's, the same every sample).
        _, (self.fill_rows, self.fill_cols) = ndimage.distance_transform_edt(
            ~self.skin.maps.mask, return_indices=True
        )
        self.forearm = Forearm.load(self.asset) if self.config.forearm else None
        if self.forearm is not None:
            # One mesh, one atlas: the hand's map on the left half, the arm's on the right.
            self.arm_faces = torch.cat([self.faces, self.forearm.faces])
            self.arm_neighbours = edge_neighbours(self.arm_faces)
            hand_uv = self.uv_corners * torch.tensor([0.5, 1.0])
            arm_uv = self.forearm.uvs[self.forearm.faces]
            arm_uv = torch.stack(
                [0.5 + ATLAS_MARGIN + arm_uv[..., 0] * (0.5 - 2 * ATLAS_MARGIN), arm_uv[..., 1]], -1
            )
            self.arm_uv_corners = torch.cat([hand_uv, arm_uv[None]], 1)
            self.face_joint = torch.cat(
                [self.face_joint, torch.full((len(self.forearm.faces),), -1)]
            )

    def __len__(self) -> int:
        return self.config.count

    def rng(self, index: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, index])

    def __getitem__(self, index: int) -> HandSample:
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        with single_thread(), torch.no_grad():
            return self.generate(index)

    def _draw_scene(self, rng: np.random.Generator) -> _Scene:
        """Shape, pose, texture, camera and crop box: everything drawn before rendering."""
        cfg = self.config
        betas = sample_betas(rng)
        hand_pose = self.prior.sample(rng).reshape(-1)
        if cfg.view == "photo":
            global_orient = photo_view(rng, cfg.egocentric_prob)
        else:
            global_orient = sample_global_orient(rng, cfg.egocentric_prob)
        skin = self.skin.sample(rng)
        # On the uint8 grid, so a sample written to a shard reads back identical.
        tex = dequantize_texture(quantize_texture(skin.texture))
        out = self.layer(
            torch.tensor(global_orient[None], dtype=torch.float32),
            torch.tensor(hand_pose[None], dtype=torch.float32),
            torch.tensor(betas[None], dtype=torch.float32),
        )
        k_full, cam_t, image_size = self.place_camera(rng, out.vertices[0].numpy())
        t = torch.tensor(cam_t, dtype=torch.float32)
        kp3d = (out.keypoints + t)[0].numpy()
        centre, side = self.crop_box(rng, project_points(kp3d, k_full))
        arm = None
        if self.forearm is not None:
            pose = self.forearm.sample(rng)
            arm_verts = self.forearm.pose(out.vertices[0], out.transforms[0, 0], pose) + t
            arm_map = self.forearm.texture(rng, self.forearm.wrist_colour(tex, skin.mask), pose)
            arm = (arm_verts[None], arm_map)
        return _Scene(
            betas,
            hand_pose,
            global_orient,
            tex,
            skin.mask,
            out.vertices + t,
            kp3d,
            k_full,
            cam_t,
            image_size,
            centre,
            side,
            arm,
        )

    def generate(self, index: int, occluders: list[Occluder] | None = None) -> HandSample:
        """Draw and render sample `index`; `occluders` replaces the random ones (for tests)."""
        cfg, rng = self.config, self.rng(index)
        s = cfg.crop_size
        sc = self._draw_scene(rng)
        kp3d = sc.keypoints_3d
        k_crop = np.vstack([crop_matrix(sc.centre, sc.side, s), [0.0, 0.0, 1.0]]) @ sc.k_full

        obj = self.held_object(index, kp3d)
        image, _, frags = self.render(rng, sc.vertices, sc.texture, k_crop, (s, s), sc.arm, obj)
        kp_crop = project_points(kp3d, k_crop)
        hand_box = np.concatenate([kp_crop.min(0), kp_crop.max(0)])
        if occluders is None:
            occluders = []
            if rng.random() < cfg.occluder_prob:
                occluders.append(sample_occluder(rng, s, hand_box))
                if rng.random() < 0.5:
                    occluders.append(sample_occluder(rng, s, hand_box))
        occluded = np.zeros((s, s), bool)
        for occ in occluders:
            image = np.where(occ.mask[..., None], occ.rgb, image)
            occluded |= occ.mask
        kp_full = project_points(kp3d, sc.k_full)
        image = self.finish(rng, image, s / sc.side, float((kp_full.max(0) - kp_full.min(0)).max()))

        visible = self.keypoint_visibility(kp_crop, kp3d[:, 2], frags, occluded)
        ones = np.ones((21, 1), np.float32)
        return HandSample(
            image=image,
            keypoints_2d=np.concatenate([kp_crop, ones], 1).astype(np.float32),
            keypoints_3d=np.concatenate([kp3d, ones], 1).astype(np.float32),
            keypoint_visible=visible,
            box_center=np.asarray(sc.centre, np.float32),
            box_size=float(sc.side),
            image_size=np.asarray(sc.image_size, np.float32),
            right=True,
            global_orient=sc.global_orient.astype(np.float32),
            hand_pose=sc.hand_pose.astype(np.float32),
            betas=sc.betas.astype(np.float32),
            has_pose=True,
            has_betas=True,
            cam_t=np.asarray(sc.cam_t, np.float32),
            intrinsics=k_crop.astype(np.float32),
            vertices=sc.vertices[0].numpy().astype(np.float32),
            texture=sc.texture,
            texture_mask=sc.texture_mask.copy(),
            hand_mask=self.hand_pixels(frags)[0].numpy() & ~occluded,
            name=f"synth/{self.seed}/{index}",
        )

    def full_image(self, index: int) -> FullImage:
        """Sample `index` rendered into its whole camera image instead of the crop.

        The same hand, camera and crop box as `self[index]` (same random draws up to the
        crop), rendered at the full resolution over its own background, with the same held
        object but without the image-space occluders: what a user's photo plus a hand box
        looks like.
        """
        with single_thread(), torch.no_grad():
            rng = self.rng(index)
            sc = self._draw_scene(rng)
            w, h = sc.image_size
            obj = self.held_object(index, sc.keypoints_3d)
            image, _, frags = self.render(
                rng, sc.vertices, sc.texture, sc.k_full, (h, w), sc.arm, obj
            )
            kp = project_points(sc.keypoints_3d, sc.k_full)
            visible = self.keypoint_visibility(
                kp, sc.keypoints_3d[:, 2], frags, np.zeros((h, w), bool)
            )
            if self.config.camera is not None:
                side = float((kp.max(0) - kp.min(0)).max())
                photo = apply_camera(rng, image, 1.0, self.config.camera, side)
            else:  # the plain engine's full image had no noise
                photo = (np.clip(image, 0, 1) * 255).round().astype(np.uint8)
        return FullImage(
            image=photo,
            bbox=np.concatenate([kp.min(0), kp.max(0)]).astype(np.float32),
            keypoints_2d=kp.astype(np.float32),
            keypoint_visible=visible,
            keypoints_3d=sc.keypoints_3d.astype(np.float32),
            vertices=sc.vertices[0].numpy().astype(np.float32),
            intrinsics=sc.k_full.astype(np.float32),
            crop_center=np.asarray(sc.centre, np.float32),
            crop_size=float(sc.side),
            global_orient=sc.global_orient.astype(np.float32),
        )

    def held_object(self, index: int, keypoints_3d: np.ndarray) -> HeldObject | None:
        """Sample `index`'s held object for its camera-frame keypoints (21, 3), or None; from
        its own rng stream, so the other draws do not depend on it."""
        cfg = self.config
        if cfg.held_object_prob <= 0.0:
            return None
        rng = np.random.default_rng([self.seed, index, HELD_OBJECT_STREAM])
        if rng.random() >= cfg.held_object_prob:
            return None
        return draw_held_object(rng, keypoints_3d, cfg.held_object_front)

    def finish(
        self, rng: np.random.Generator, image: np.ndarray, scale: float, hand_px: float
    ) -> np.ndarray:
        """(H, W, 3) float render -> uint8 photo: the camera's effects (`scale`: output
        pixels per full-photo pixel; `hand_px`: the keypoint box side in the full photo), or
        the plain engine's Gaussian noise."""
        cfg = self.config
        if cfg.camera is not None:
            return apply_camera(rng, image, scale, cfg.camera, hand_px)
        noise = rng.uniform(0, cfg.noise_std)
        image = image + rng.normal(0.0, 1.0, image.shape).astype(np.float32) * noise
        return (np.clip(image, 0, 1) * 255).round().astype(np.uint8)

    def place_camera(self, rng: np.random.Generator, verts: np.ndarray):
        """Full-image intrinsics (3, 3), hand translation (3,) and image size (W, H)."""
        cfg = self.config
        w, h = IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
        f = rng.uniform(*cfg.fov_scale) * max(w, h)
        k = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
        length = np.linalg.norm(verts.max(0) - verts.min(0))
        depth = f * length / (rng.uniform(*cfg.hand_fraction) * min(w, h))
        # The hand's centre at a random pixel, away from the border by about its own size.
        half = 0.5 * length * f / depth
        px = rng.uniform(
            [min(half, w / 2), min(half, h / 2)], [max(w - half, w / 2), max(h - half, h / 2)]
        )
        centre = np.array([(px[0] - w / 2) / f * depth, (px[1] - h / 2) / f * depth, depth])
        return k, centre - (verts.max(0) + verts.min(0)) / 2, (w, h)

    def crop_box(self, rng: np.random.Generator, kp_full: np.ndarray):
        """HaMeR-style crop around the keypoints, jittered: centre (2,), side."""
        cfg = self.config
        lo, hi = kp_full.min(0), kp_full.max(0)
        side = cfg.box_rescale * max(hi - lo) * rng.uniform(*cfg.box_scale_jitter)
        centre = (lo + hi) / 2 + rng.normal(0.0, cfg.box_shift_jitter, 2) * side
        return centre, side

    def _surface(self, verts, faces, uv_corners, tex_t, k: np.ndarray, size: tuple[int, int]):
        """Screen vertices, fragments, albedo (1, H, W, 3) and unit normals (1, H, W, 3)."""
        screen = project(verts, torch.tensor(k, dtype=torch.float32))
        frags = rasterize(screen, faces, size)
        uv = interpolate(uv_corners, frags.face_id, frags.bary)
        albedo = texture(tex_t, uv, frags.mask)
        n = torch.nn.functional.normalize(
            interpolate(vertex_normals(verts, faces), frags.face_id, frags.bary, faces), dim=-1
        )
        return screen, frags, albedo, n

    def hand_pixels(self, frags) -> torch.Tensor:
        """(B, H, W) bool: pixels where the hand (not the forearm) is seen."""
        return frags.mask & (frags.face_id < self.num_hand_faces)

    def render(
        self,
        rng,
        verts,
        tex: np.ndarray,
        k: np.ndarray,
        size: tuple[int, int],
        arm: tuple[torch.Tensor, np.ndarray] | None = None,
        obj: HeldObject | None = None,
    ):
        """Shaded, antialiased hand (and its forearm, `arm`: (1, Va, 3) vertices and map, and
        a held object `obj`) over a background, through intrinsics `k` (3, 3).

        Returns image (H, W, 3) float, alpha (H, W) and the fragments, for size (H, W); face
        ids from `num_hand_faces` on are the forearm's, then the object's (`len(face_joint)`
        on).
        """
        cfg = self.config
        faces, neighbours, uv_corners = self.faces, self.neighbours, self.uv_corners
        if cfg.seam_fill:
            tex = tex[self.fill_rows, self.fill_cols]
        if arm is not None:
            verts = torch.cat([verts, arm[0]], 1)
            tex = np.concatenate([tex, arm[1]], 1)
            faces, neighbours, uv_corners = self.arm_faces, self.arm_neighbours, self.arm_uv_corners
        tex_t = torch.from_numpy(np.ascontiguousarray(tex.transpose(2, 0, 1)))[None]
        if obj is not None:
            verts, faces, neighbours, uv_corners = self._with_object(
                verts, faces, neighbours, uv_corners, obj
            )
        screen, frags, albedo, n = self._surface(verts, faces, uv_corners, tex_t, k, size)
        own = None
        if obj is not None:
            own, albedo, n = self._object_surface(obj, frags, verts, faces, uv_corners, albedo, n)
        if cfg.lighting is None:
            rgb, bg_t = self._plain_light(rng, albedo, n, size)
            rgba = torch.cat([rgb, frags.mask[..., None].float()], -1)
            rgba = antialias(rgba, frags.face_id, frags.depth, screen, faces, neighbours)
            alpha = rgba[..., 3:].clamp(0, 1)
        else:
            bg = np.ascontiguousarray(
                self.backgrounds.sample(rng, max(size))[0][: size[0], : size[1]]
            )
            light = draw_light(rng, cfg.lighting, bg)
            xy = screen[0, : self.asset.num_vertices, :2]
            hand_px = float((xy.max(0).values - xy.min(0).values).max())
            points = surface_points(verts, faces, frags)
            shadow = shadow_mask(verts, faces, points, frags.mask[0], light.to_light)
            rgb = shade(light, albedo[0], n[0], points, frags.mask[0], shadow, hand_px)[None]
            if own is not None:  # the same light, without skin's wrap, with the object's sheen
                material = dataclasses.replace(
                    light, wrap=0.0, specular=obj.specular, shininess=obj.shininess
                )
                rgb_obj = shade(material, albedo[0], n[0], points, own[0], shadow, hand_px)
                rgb = torch.where(own[..., None], rgb_obj[None], rgb)
            # The light on the hand is scaled to the metered level; the background is a
            # picture already exposed (scaling it too blew out most backgrounds to white).
            rgb = rgb * metering_gain(light, rgb[0], albedo[0], self.hand_pixels(frags)[0])
            rgba = torch.cat([rgb, frags.mask[..., None].float()], -1)
            rgba = antialias(rgba, frags.face_id, frags.depth, screen, faces, neighbours)
            alpha = rgba[..., 3:].clamp(0, 1)
            bg_t = torch.from_numpy(
                drop_shadow(light, bg, alpha[0, ..., 0].numpy(), hand_px).astype(np.float32)
            )[None]
        img = rgba[..., :3] + (1 - alpha) * bg_t  # rgb is premultiplied by coverage
        return img[0].numpy(), alpha[0, ..., 0].numpy(), frags

    def _with_object(self, verts, faces, neighbours, uv_corners, obj: HeldObject):
        """The scene's vertices, faces, adjacency and UV corners with `obj` appended (its own
        faces after the hand's and the forearm's; no edge shared between them)."""
        nv, nf = verts.shape[1], faces.shape[0]
        obj_nb = obj.neighbours.clone()
        obj_nb[..., 0] = torch.where(obj_nb[..., 0] >= 0, obj_nb[..., 0] + nf, obj_nb[..., 0])
        obj_nb[..., 1] = torch.where(obj_nb[..., 1] >= 0, obj_nb[..., 1] + nv, obj_nb[..., 1])
        return (
            torch.cat([verts, obj.vertices], 1),
            torch.cat([faces, obj.faces + nv]),
            torch.cat([neighbours, obj_nb]),
            torch.cat([uv_corners, obj.uv_corners], 1),
        )

    def _object_surface(self, obj: HeldObject, frags, verts, faces, uv_corners, albedo, n):
        """Where the object is seen (1, H, W) bool, and the albedo and normals (1, H, W, 3)
        with its own there: its map at its UVs, its mesh's normals (creases stay sharp)."""
        first = faces.shape[0] - obj.faces.shape[0]
        own = frags.face_id >= first
        uv = interpolate(uv_corners, frags.face_id, frags.bary)
        obj_tex = torch.from_numpy(np.ascontiguousarray(obj.albedo.transpose(2, 0, 1)))[None]
        albedo = torch.where(own[..., None], texture(obj_tex, uv, own), albedo)
        normals = torch.cat(
            [torch.zeros(1, verts.shape[1] - obj.vertices.shape[1], 3), obj.normals], 1
        )
        n_obj = torch.nn.functional.normalize(
            interpolate(normals, frags.face_id, frags.bary, faces), dim=-1
        )
        return own, albedo, torch.where(own[..., None], n_obj, n)

    def _plain_light(self, rng, albedo, n, size):
        """The plain engine's light: ambient + one diffuse light from the camera's hemisphere
        (OpenCV z points away from the camera), a colour tint; then its background."""
        cfg = self.config
        light = rng.normal(size=3)
        light[2] = -abs(light[2]) - 0.5
        light = torch.tensor(light / np.linalg.norm(light), dtype=torch.float32)
        tint = torch.tensor(1.0 + rng.normal(0, 0.06, 3), dtype=torch.float32)
        amb, dif = rng.uniform(*cfg.ambient), rng.uniform(*cfg.diffuse)
        shade = amb + dif * (n @ -light).clamp_min(0.0)
        rgb = albedo * shade[..., None] * tint
        bg, _ = self.backgrounds.sample(rng, max(size))
        return rgb, torch.from_numpy(np.ascontiguousarray(bg[: size[0], : size[1]]))[None]

    def keypoint_visibility(self, kp_crop, kp_depth, frags, occluded: np.ndarray) -> np.ndarray:
        """(21,) bool: in the crop, not under an occluder, and its own surface is in front."""
        h, w = occluded.shape
        px = np.floor(kp_crop).astype(int)
        inside = (px >= 0).all(1) & (px[:, 0] < w) & (px[:, 1] < h)
        visible = np.zeros(21, bool)
        face_id = frags.face_id[0].numpy()
        depth = frags.depth[0].numpy()
        for k in np.flatnonzero(inside):
            x, y = px[k]
            f = face_id[y, x]
            # A held object's face (ids past the hand's and the forearm's) hides the keypoint.
            if f < 0 or occluded[y, x] or f >= len(self.face_joint):
                continue
            kind = "tip" if MANO_TO_OPENPOSE[k] >= 16 else "joint"
            own = int(self.face_joint[f]) in self.neighbourhoods[k]
            visible[k] = own and kp_depth[k] - depth[y, x] < SELF_OCCLUSION_DEPTH[kind]
        return visible


def project_points(points: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) -> pixels (N, 2) with intrinsics K (3, 3)
    (`handtex.raster.project`'s pixels)."""
    return raster.project(points, k)[:, :2]
