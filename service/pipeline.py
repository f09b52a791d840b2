"""Photo (+ hand box) -> hands: mesh, camera, MANO parameters, completed texture, overlay.

Numpy only. The steps, each timed (`StageTimer`), each one of `handtex`'s documented
conventions:

0. hands (`find_hands`, ARCHITECTURE.md section 5b): without a box, MediaPipe's palm
   detector finds every hand and its landmark network gives each one's 21 keypoints,
   handedness and presence (`handtex.frontend`); with a box, the landmark network reads the
   hand inside it. The side is the landmark network's call unless the caller gives one, and
   the hand box is the box of the 21 keypoints (HaMeR's demo crops around its keypoint
   detector's box the same way) or the caller's box.
1-2 (default, `mesh="fit"`): our hand model fitted to the front end's 21 keypoints and
   metric world landmarks by a few Levenberg-Marquardt steps under the pose prior
   (`handtex.fit`), started from the keypoint regressor (`keypoint_regressor.onnx`: the
   front end's outputs -> pose, shape, camera) or, without that model, from the landmarks
   by Kabsch and bone-direction IK; in HaMeR's full-image camera below; left hands are
   mirrored into right ones for the regressor and inside the fit.
1. (`mesh="regressor"`) crop: HaMeR's square crop around the box
   (`handtex.camera.bbox_to_crop`, side 2 x the box's longer side), warped to the
   regressor's input size. (`reconstruct` without a box, kept for callers that want it,
   takes the photo's centred square, side max(W, H), and reports the box whose HaMeR crop it
   is.) Left hands: the crop is mirrored (`crop_matrix(flip=True)`), the regressor sees a
   right hand, and its outputs are mirrored back (`handtex.mirror`: points x -> -x,
   rotations M R M, face winding reversed, weak-perspective tx -> -tx).
2. (`mesh="regressor"`) regressor (ONNX). Its `vertices`/`joints` are not translated; the
   translation for the full photo comes from its weak-perspective camera by
   `cam_crop_to_full`, with HaMeR's full-image camera (focal 5000 / 256 x max(W, H),
   principal point at the image centre), the camera the fit uses too. `keypoints_2d` are
   `joints_3d` projected through that camera, in full-image pixels, so they agree with the
   returned mesh and camera.
3. rasterize (`handtex.raster`) the mesh in the photo, downscaled to `render_max_side`
   (pixel coordinates and the intrinsics scale together; edges at 0 and W stay put), inside
   the window of the projected mesh only, so a 50 MP photo costs what its hand costs; and
   the mesh's outside only (back faces culled): through the open wrist a photo shows the
   forearm, whose colours belong to no texel of the hand's far side (drawing both windings,
   as the training renders do, would paint them there), and culling halves the work.
4. back-project: each visible pixel more than one pixel inside the silhouette gives a
   (u, v, r, g, b) sample (`handtex.back_project`'s definition, from the same fragments),
   uniformly subsampled to `texture_samples` for the completer (warmed up on 150-6000);
   samples whose colour is far from the hand's own skin are dropped first (`skin_filter`).
5. completer (ONNX) -> (T, T, 3) texture in [0, 1], row 0 at v = 1. No visible pixel (the
   hand left the photo): one padding sample, so the completer returns its prior. Then the
   texels the photo shows are put back (`handtex.observed_texture.keep_observed`, from all
   visible pixels more than OBSERVED_ERODE pixels inside the silhouette): the texture is
   the photo's where seen, completed only where unseen, blended over a few texels at the
   border.
6. overlay: the textured mesh, Lambert-shaded from the camera so its shape stays visible
   on top of the very colours it was textured with, blended over the (downscaled) photo;
   several hands share one overlay, drawn far to near.

Video (`service.batch.video`) calls `reconstruct_hands` with the hands it tracked (`found`,
step 0 skipped) and a `HandHooks` per hand: the fit's start (the previous frame's fit), a
refinement of the fit (temporal smoothing) and a `TexelMemory` (the texture accumulated over
frames); without hooks every step is as above.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np
from PIL import Image
from scipy.spatial.transform import Rotation

from handtex.back_project import background_distance
from handtex.camera import (
    BBOX_RESCALE,
    bbox_to_crop,
    cam_crop_to_full,
    crop_matrix,
    full_image_focal,
    intrinsics,
    perspective_projection,
    warp_crop,
)
from handtex.fit import FitResult, HandFitter, HandParams
from handtex.frontend.pipeline import Hand, HandFrontEnd
from handtex.mesh import vertex_normals
from handtex.mirror import mirror_faces, mirror_keypoints_2d, mirror_points, mirror_rotmat
from handtex.observed_texture import blend_observed, observed_texture
from handtex.raster import Fragments, interpolate_at, project, rasterize, sample_texture
from handtex.texture_quality import skin_samples
from service.errors import RequestError
from service.models import Models

SIDES = ("right", "left")
SIDE_CHOICES = ("auto", *SIDES)  # auto: the landmark network's handedness
HANDS_CHOICES = ("one", "all")  # one: the given box or the most confident hand
# How the mesh is made from a found hand: "fit" our hand model to the front end's keypoints
# and world landmarks (handtex.fit), or "regressor": regressor.onnx on HaMeR's crop alone.
MESH_CHOICES = ("fit", "regressor")
ERODE = 1  # the fine-tuning loss's choice (training.photometric): edge pixels mix colours
# The texels kept from the photo come from farther inside the silhouette: where the fitted
# mesh overhangs the hand's outline by a pixel or two, its edge would carry background.
OBSERVED_ERODE = 3
NEAR = 1e-3  # metres; vertices closer than this to the camera are not drawn
AMBIENT, DIFFUSE = 0.55, 0.45
# How far a fitted mesh is drawn past its keypoints' box, above or below, as a share of the
# box's longer side: 0.16 for the median hand of the real photos, 0.27 for 9 in 10, 0.45 at
# most (52 hands, `python -m bench real`). The service starts the overlay's PNG on the rows
# beyond this reach before the fit (`expected_rows`); a mesh that reaches farther costs only
# the re-encoding of the rows it reached.
MESH_REACH = 0.3
BBOX_MAX_SCALE = 8.0  # a box more than this many photo sides across is not a hand box


class StageTimer:
    """Wall-clock milliseconds per named stage, in the order they ran."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._start = time.perf_counter()

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, 1000.0 * (time.perf_counter() - start))

    def add(self, name: str, ms: float) -> None:
        """Count `ms` more milliseconds for stage `name`."""
        self.ms[name] = self.ms.get(name, 0.0) + ms

    def merge(self, other: StageTimer) -> None:
        """Add every stage of `other` (a sub-timer, e.g. one hand's) to this one."""
        for name, ms in other.ms.items():
            self.add(name, ms)

    def total(self) -> dict[str, float]:
        """Stages plus `total` (since construction), rounded to 0.01 ms."""
        out = {k: round(v, 2) for k, v in self.ms.items()}
        out["total"] = round(1000.0 * (time.perf_counter() - self._start), 2)
        return out


@dataclass
class Reconstruction:
    """One hand. Shapes: V vertices, F faces, Vt UV points; camera frame = OpenCV, metres.

    Attributes:
        side: "right" or "left". image_size: (W, H). bbox: (4,) hand box x1, y1, x2, y2.
        vertices: (V, 3) camera frame. faces, faces_uv: (F, 3), CCW from outside (mirrored
            winding for left hands). uvs: (Vt, 2), v up.
        joints: (21, 3) camera frame, OpenPose order. keypoints_2d: (21, 2) image pixels.
        focal_length: (fx, fy); principal_point: (cx, cy); translation: (3,) added to the
            model-frame mesh to place it in the camera.
        global_orient: (3,) axis-angle; hand_pose: (15, 3) axis-angle, MANO order; betas (10,).
        texture: (T, T, 3) float in [0, 1] or None. overlay: (h, w, 3) uint8 or None.
        samples: visible pixels given to the completer.
        hand: what the front end saw (landmarks, presence, handedness), None without it.
        fit: the fit's result (residuals, iterations) when the mesh was fitted.
        view: where the mesh is in the downscaled photo (for a shared overlay), or None.
        timings_ms: this hand's stages.
    """

    side: str
    image_size: tuple[int, int]
    bbox: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    faces_uv: np.ndarray
    joints: np.ndarray
    keypoints_2d: np.ndarray
    focal_length: tuple[float, float]
    principal_point: tuple[float, float]
    translation: np.ndarray
    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    texture: np.ndarray | None = None
    overlay: np.ndarray | None = None
    samples: int = 0
    hand: Hand | None = None
    fit: FitResult | None = field(default=None, repr=False)
    view: RenderView | None = field(default=None, repr=False)
    timings_ms: dict[str, float] = field(default_factory=dict)


# A caller's memory of what earlier photos showed of one hand (a video track):
# (uv (L, 2), rgb (L, 3)) of this photo's kept texels -> the samples to complete from and
# keep, e.g. every texel seen so far (service.batch.texture_memory).
TexelMemory = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class HandHooks:
    """Per-hand state a caller threads through the pipeline (a video track's), all optional.

    init: the fit's start instead of the keypoint regressor's (e.g. the previous frame's).
    refine_fit: applied to the fit's result before texturing (e.g. temporal smoothing).
    texels: `TexelMemory`: the texture is completed from and keeps what it returns.
    complete: called instead of `Pipeline.complete` (uv (L, 2), rgb (L, 3)) -> (T, T, 3),
        e.g. a video track's, which runs the completer only every few frames.
    """

    init: HandParams | None = None
    refine_fit: Callable[[FitResult], FitResult] | None = None
    texels: TexelMemory | None = None
    complete: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None


@dataclass
class HandsResult:
    """Every hand reconstructed from one photo (`Pipeline.reconstruct_hands`).

    Attributes:
        image_size: (W, H). hands: by decreasing presence. overlay: (h, w, 3) uint8 with all
            hands drawn, or None when not asked for.
    """

    image_size: tuple[int, int]
    hands: list[Reconstruction]
    overlay: np.ndarray | None = None


def check_bbox(bbox: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """A hand box (4,) that makes sense for a (W, H) photo, as float64.

    Raises:
        RequestError: 422 if not finite, empty, absurdly large, or outside the photo.
    """
    bbox = np.asarray(bbox, np.float64).reshape(-1)
    text = ",".join(f"{v:g}" for v in bbox)
    if bbox.shape != (4,) or not np.isfinite(bbox).all():
        raise RequestError(422, f"bbox: expected 4 finite numbers x1,y1,x2,y2, got {text!r}")
    x1, y1, x2, y2 = bbox
    if x2 - x1 < 1 or y2 - y1 < 1:
        raise RequestError(
            422,
            f"bbox: x2 must exceed x1 and y2 exceed y1 by at least one "
            f"pixel (x1,y1,x2,y2 = {text})",
        )
    w, h = image_size
    if x2 <= 0 or y2 <= 0 or x1 >= w or y1 >= h:
        raise RequestError(
            422,
            f"bbox {text} lies outside the {w}x{h} image; give the hand's "
            "box in the image's pixels (x right, y down)",
        )
    if max(x2 - x1, y2 - y1) > BBOX_MAX_SCALE * max(w, h):
        raise RequestError(
            422,
            f"bbox {text} is more than {BBOX_MAX_SCALE:g} times larger "
            f"than the {w}x{h} image; give the hand's box",
        )
    return bbox


def hand_box(bbox: np.ndarray | None, image_size: tuple[int, int]) -> np.ndarray:
    """The box whose HaMeR crop is used: `bbox`, or, without one, the box whose crop is the
    photo's own centred square (side max(W, H))."""
    if bbox is not None:
        return check_bbox(bbox, image_size)
    w, h = image_size
    half = max(w, h) / (2.0 * BBOX_RESCALE)
    return np.array([w / 2 - half, h / 2 - half, w / 2 + half, h / 2 + half])


def rotmat_to_axis_angle(rotmat: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) axis-angle (nearest rotation if not exact)."""
    flat = np.asarray(rotmat, np.float64).reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape(*rotmat.shape[:-2], 3)


def subsample(count: int, keep: int, seed: int = 0) -> np.ndarray:
    """Indices of `keep` of `count` items, uniform without replacement, in ascending order
    (deterministic: the same photo gives the same texture). keep <= 0 keeps all."""
    if keep <= 0 or count <= keep:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, keep, replace=False))


@dataclass
class RenderView:
    """The downscaled photo the texture and overlay are made in, and where the mesh is.

    Attributes:
        image: (h, w, 3) uint8 photo at the render scale. k: (3, 3) its intrinsics.
        window: (x0, y0, x1, y1) pixel window of the projected mesh (may be empty).
        frags: fragments of the mesh inside the window (None if it is empty).
        scale: (sx, sy) render pixels per photo pixel.

    The back-projected samples, the kept texels and the overlay all read the mesh's pixels
    of one view: `foreground` and `Pipeline.pixel_uv` compute them once per view.
    """

    image: np.ndarray
    k: np.ndarray
    window: tuple[int, int, int, int]
    frags: Fragments | None
    scale: tuple[float, float]
    _uv: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _shade: np.ndarray | None = field(default=None, repr=False)

    @property
    def rows(self) -> tuple[int, int]:
        """The rows [y0, y1) of `image` the mesh may be drawn on ((0, 0) when none)."""
        return (self.window[1], self.window[3]) if self.frags is not None else (0, 0)

    @cached_property
    def foreground(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The mesh's pixels in the window, row-major: ys, xs (L,) window pixels and their
        Chebyshev distance to the background (L,), 1 on the silhouette's edge (eroding by e
        keeps distance > e: `handtex.back_project.visible_mask`)."""
        if self.frags is None:
            empty = np.zeros(0, np.int64)
            return empty, empty, np.zeros(0, np.float32)
        ys, xs = np.nonzero(self.frags.mask)
        return ys, xs, background_distance(self.frags.face_id)[ys, xs]

    @cached_property
    def pixels(self) -> np.ndarray:
        """(L,) `foreground`'s pixels as indices into `image`'s flattened pixels (h w): 1-D
        gathers of (L, 3) colours, several times numpy's 2-D fancy indexing."""
        ys, xs, _ = self.foreground
        x0, y0 = self.window[:2]
        return (ys + y0) * self.image.shape[1] + (xs + x0)


class Pipeline:
    """Everything /reconstruct and /complete-texture compute, given loaded `Models`."""

    def __init__(
        self,
        models: Models,
        texture_samples: int = 4000,
        render_max_side: int = 1280,
        overlay_alpha: float = 0.8,
        concurrency: int = 2,
        keep_observed: bool = True,
        mesh: str = "fit",
        skin_filter: bool = True,
    ):
        if mesh not in MESH_CHOICES:
            raise ValueError(f"mesh: expected one of {MESH_CHOICES}, got {mesh!r}")
        self.models = models
        self.keep_observed = keep_observed
        # Drop back-projected samples whose colour is far from the hand's own skin
        # (`handtex.texture_quality.skin_samples`; issue 23, bench/results/texture_real.md).
        self.skin_filter = skin_filter
        self.mesh = mesh
        self.fitter = HandFitter(models.asset)
        self.texture_samples = texture_samples
        self.render_max_side = render_max_side
        self.overlay_alpha = overlay_alpha
        self._slots = threading.BoundedSemaphore(concurrency)
        # One helper thread per request computed at once (`texture_and_overlay`).
        self._helper = ThreadPoolExecutor(max(1, concurrency), thread_name_prefix="handtex-tex")
        asset = models.asset
        self._topology = {
            "right": (asset.faces.astype(np.int64), asset.faces_uv.astype(np.int64)),
            "left": (
                mirror_faces(asset.faces.astype(np.int64)),
                mirror_faces(asset.faces_uv.astype(np.int64)),
            ),
        }
        self.uvs = asset.uvs.astype(np.float64)
        self.uv_mask = None if asset.uv_mask.shape[0] != models.texture_size else asset.uv_mask
        # The networks' own time is its own stage (palm_detector, landmark_network), apart
        # from the front end's numpy work around them (stage frontend), so the stages stay
        # disjoint. Each request computes in one thread: the timer is thread-local.
        self._local = threading.local()
        self.frontend = HandFrontEnd(
            self._timed("palm_detector", models.frontend.palm),
            self._timed("landmark_network", models.frontend.landmarks),
        )

    @contextmanager
    def slot(self, timer: StageTimer) -> Iterator[None]:
        """Hold one of the `concurrency` compute slots (time spent waiting: stage `queue`)."""
        with timer.stage("queue"):
            self._slots.acquire()
        try:
            yield
        finally:
            self._slots.release()

    def _timed(self, stage: str, model):
        """`model` (a callable) timed as `stage` on the calling thread's request timer."""

        def call(images):
            timer = getattr(self._local, "timer", None)
            if timer is None:
                return model(images)
            with timer.stage(stage):
                return model(images)

        return call

    def topology(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(faces, faces_uv) for `side`, (F, 3) int64."""
        return self._topology[side]

    # -- /reconstruct ------------------------------------------------------------------------

    def find_hands(
        self,
        image: np.ndarray,
        bbox: np.ndarray | None = None,
        hands: str = "one",
        timer: StageTimer | None = None,
    ) -> list[Hand]:
        """Step 0: the hands in an (H, W, 3) uint8 photo, by decreasing presence.

        With `bbox` (4,): the one hand in it. Without: every hand the detector finds, or for
        `hands="one"` the most confident (a 422 when there is none: nothing to reconstruct).
        """
        if hands not in HANDS_CHOICES:
            raise RequestError(422, f"hands: expected 'one' or 'all', got {hands!r}")
        timer = timer or StageTimer()
        height, width = image.shape[:2]
        box = None if bbox is None else check_bbox(bbox, (width, height))
        networks = StageTimer()
        self._local.timer = networks
        start = time.perf_counter()
        try:
            if box is not None:
                found = [self.frontend.landmarks_in_box(image, box)]
            else:
                found = self.frontend.detect_hands(image)
        finally:
            self._local.timer = None
        spent = 1000.0 * (time.perf_counter() - start)
        timer.add("frontend", spent - sum(networks.ms.values()))
        timer.merge(networks)
        if box is not None:
            return found
        if not found and hands == "one":
            raise RequestError(
                422,
                f"no hand found in the {width}x{height} photo; send a photo "
                "where a hand is visible, or give its box in bbox "
                "(x1,y1,x2,y2)",
            )
        return found[:1] if hands == "one" else found

    def reconstruct_hands(
        self,
        image: np.ndarray,
        side: str = "auto",
        bbox: np.ndarray | None = None,
        hands: str = "one",
        texture: bool = True,
        overlay: bool = True,
        timer: StageTimer | None = None,
        found: list[Hand] | None = None,
        hooks: Sequence[HandHooks] | None = None,
        on_found: Callable[[list[Hand], np.ndarray], None] | None = None,
        on_view: Callable[[RenderView], None] | None = None,
        on_textures: Callable[[list[Reconstruction]], None] | None = None,
    ) -> HandsResult:
        """Steps 0-6 for every hand `find_hands` gives (one overlay with all of them).

        Args:
            side: "auto" (each hand's handedness), "right" or "left" (every hand).
            bbox: (4,) the hand's box x1, y1, x2, y2 in pixels, or None to detect.
            hands: "one" or "all". texture, overlay: what to compute.
            found: the hands already found (e.g. tracked from the previous video frame):
                step 0 is skipped. hooks: one `HandHooks` per found hand (mesh="fit").
            on_found: called with the hands found and the render-scale photo their overlay
                is drawn on, before any mesh is made (the service starts encoding the
                overlay's rows away from the hands then: `expected_rows`).
            on_view: called with each hand's `RenderView` once its mesh is rasterized and
                back-projected, before the completer runs (the service then knows the rows
                the hands are drawn on, `RenderView.rows`, and starts encoding the others).
            on_textures: called with the hands once their textures are done, before the
                overlay is drawn (the service starts encoding the textures then).
        """
        if side not in SIDE_CHOICES:
            raise RequestError(422, f"side: expected 'auto', 'right' or 'left', got {side!r}")
        timer = timer or StageTimer()
        height, width = image.shape[:2]
        if found is None:
            found = self.find_hands(image, bbox, hands, timer)
        if hooks is not None and len(hooks) != len(found):
            raise ValueError(f"hooks: {len(hooks)} for {len(found)} hands")
        small = None
        if (texture or overlay) and found:
            with timer.stage("downscale"):
                small = self.downscale(image)
            if on_found is not None:
                on_found(found, small)
        # The overlay's canvas, copied from the photo on the helper thread while the hands are
        # fitted (numpy copies without the GIL; the fit leaves a core free).
        canvas = self._helper.submit(np.copy, small) if overlay and small is not None else None
        recs = []
        for i, hand in enumerate(found):
            own = StageTimer()
            hand_side = hand.side if side == "auto" else side
            if self.mesh == "fit":
                rec = self.reconstruct_fitted(
                    image,
                    hand,
                    hand_side,
                    bbox,
                    texture=texture or overlay,
                    overlay=False,
                    shade=overlay,
                    timer=own,
                    small=small,
                    hooks=hooks[i] if hooks else None,
                    on_view=on_view,
                )
            else:
                rec = self.reconstruct(
                    image,
                    hand_side,
                    bbox if bbox is not None else hand.bbox,
                    texture=texture or overlay,
                    overlay=False,
                    timer=own,
                    shade=overlay,
                    small=small,
                    on_view=on_view,
                )
            rec.hand = hand
            rec.timings_ms = own.total()
            timer.merge(own)
            recs.append(rec)
        result = HandsResult((width, height), recs)
        if on_textures is not None:
            on_textures(recs)
        if overlay:
            with timer.stage("overlay"):
                canvas = canvas.result() if canvas is not None else self.downscale(image).copy()
                # Far to near, so a nearer hand covers a farther one where they overlap.
                for rec in sorted(recs, key=lambda r: -float(r.translation[2])):
                    self.draw_overlay(
                        canvas, rec.view, rec.vertices, rec.faces, rec.faces_uv, rec.texture
                    )
                result.overlay = canvas
            if len(recs) == 1:
                recs[0].overlay = canvas
        if not texture:
            for rec in recs:
                rec.texture = None
        return result

    def reconstruct(
        self,
        image: np.ndarray,
        side: str = "right",
        bbox: np.ndarray | None = None,
        texture: bool = True,
        overlay: bool = True,
        timer: StageTimer | None = None,
        small: np.ndarray | None = None,
        shade: bool = False,
        on_view: Callable[[RenderView], None] | None = None,
    ) -> Reconstruction:
        """Steps 1-6 for one hand of known side and box on an (H, W, 3) uint8 RGB photo.

        Args:
            side: "right" or "left". bbox: (4,) x1, y1, x2, y2 pixels, or None (the photo's
                centred square is the crop). texture, overlay: what to compute (an overlay
                needs the texture). small: the photo already `downscale`d, if at hand.
                shade: shade the mesh for an overlay drawn later (`texture_and_overlay`).
                on_view: as in `reconstruct_hands`.
        """
        if side not in SIDES:
            raise RequestError(422, f"side: expected 'right' or 'left', got {side!r}")
        timer = timer or StageTimer()
        height, width = image.shape[:2]
        size = np.array([width, height], np.float64)
        models = self.models
        left = side == "left"
        with timer.stage("crop"):
            box = hand_box(bbox, (width, height))
            centre, crop_side = bbox_to_crop(box)
            matrix = crop_matrix(centre, crop_side, models.crop_size, flip=left)
            crop = warp_crop(image, matrix, models.crop_size)
        with timer.stage("regressor"):
            out = models.regress(crop[None])
        with timer.stage("camera"):
            verts, joints = out["vertices"][0], out["joints"][0]
            cam = out["cam"][0].copy()
            orient, pose = out["global_orient"][0], out["hand_pose"][0]
            if left:
                verts, joints = mirror_points(verts), mirror_points(joints)
                orient, pose = mirror_rotmat(orient), mirror_rotmat(pose)
                cam[1] = -cam[1]
            focal = float(full_image_focal(size, models.focal_length, models.crop_size))
            translation = cam_crop_to_full(
                cam, np.asarray(centre, np.float64), np.float64(crop_side), size, focal
            )
            verts_cam, joints_cam = verts + translation, joints + translation
            principal = (width / 2.0, height / 2.0)
            keypoints = perspective_projection(joints_cam, np.float64(focal), np.array(principal))
            faces, faces_uv = self.topology(side)
        result = Reconstruction(
            side=side,
            image_size=(width, height),
            bbox=box,
            vertices=verts_cam,
            faces=faces,
            uvs=self.uvs,
            faces_uv=faces_uv,
            joints=joints_cam,
            keypoints_2d=keypoints,
            focal_length=(focal, focal),
            principal_point=principal,
            translation=translation,
            global_orient=rotmat_to_axis_angle(orient).reshape(3),
            hand_pose=rotmat_to_axis_angle(pose),
            betas=out["betas"][0],
        )
        return self.texture_and_overlay(
            result, image, texture, overlay, timer, small, shade=shade, on_view=on_view
        )

    def reconstruct_fitted(
        self,
        image: np.ndarray,
        hand: Hand,
        side: str,
        bbox: np.ndarray | None = None,
        texture: bool = True,
        overlay: bool = True,
        timer: StageTimer | None = None,
        small: np.ndarray | None = None,
        hooks: HandHooks | None = None,
        shade: bool = False,
        on_view: Callable[[RenderView], None] | None = None,
    ) -> Reconstruction:
        """Steps 1-2 by fitting instead of regressing (`HANDTEX_MESH=fit`): our hand fitted to
        the front end's 2D keypoints and metric world landmarks (`handtex.fit`, initialised
        from the landmarks), in HaMeR's full-image camera; then steps 3-6.

        Args:
            hand: the front end's hand. side: "right" or "left". bbox: the box reported (the
                caller's, or None for the keypoints' box). hooks: a caller's per-hand state.
                shade, on_view: as in `reconstruct`.
        """
        hooks = hooks or HandHooks()
        if side not in SIDES:
            raise RequestError(422, f"side: expected 'right' or 'left', got {side!r}")
        timer = timer or StageTimer()
        height, width = image.shape[:2]
        box = check_bbox(bbox, (width, height)) if bbox is not None else hand.bbox
        focal, principal, k = self.full_camera((width, height))
        init = hooks.init
        if init is None and self.models.keypoint_session is not None:
            with timer.stage("keypoint_regressor"):
                init = self.keypoint_init(hand, side, (width, height), focal)
        with timer.stage("fit"):
            # box_side: the fit's default, the keypoints' box, which is `hand.bbox`
            fitted = self.fitter.fit(
                hand.keypoints, k, world=hand.world_landmarks, side=side, init=init
            )
            if hooks.refine_fit is not None:
                fitted = hooks.refine_fit(fitted)
        faces, faces_uv = self.topology(side)
        result = Reconstruction(
            side=side,
            image_size=(width, height),
            bbox=box,
            vertices=fitted.vertices,
            faces=faces,
            uvs=self.uvs,
            faces_uv=faces_uv,
            joints=fitted.keypoints,
            keypoints_2d=fitted.keypoints_2d,
            focal_length=(focal, focal),
            principal_point=principal,
            translation=fitted.translation,
            global_orient=fitted.global_orient.reshape(3),
            hand_pose=fitted.hand_pose,
            betas=fitted.betas,
            hand=hand,
            fit=fitted,
        )
        return self.texture_and_overlay(
            result,
            image,
            texture,
            overlay,
            timer,
            small,
            hooks.texels,
            hooks.complete,
            shade,
            on_view,
        )

    def full_camera(
        self, image_size: tuple[int, int]
    ) -> tuple[float, tuple[float, float], np.ndarray]:
        """HaMeR's full-image camera of a (W, H) photo: focal length (pixels), principal
        point (the centre) and intrinsics K (3, 3)."""
        width, height = image_size
        focal = float(
            full_image_focal(
                np.array([width, height], np.float64),
                self.models.focal_length,
                self.models.crop_size,
            )
        )
        principal = (width / 2.0, height / 2.0)
        return focal, principal, intrinsics(focal, principal)

    def keypoint_init(
        self, hand: Hand, side: str, image_size: tuple[int, int], focal: float
    ) -> HandParams:
        """The fit's start from the keypoint regressor, in the photo's frame for `side`.

        The regressor reads a right hand: a left one is mirrored in the photo first
        (keypoints x -> W - x, world x -> -x), which is the fit's own mirror about the
        principal point, so its answer is the right-hand start that the fit mirrors back."""
        width, height = image_size
        keypoints, world = hand.keypoints, hand.world_landmarks
        if side == "left":
            keypoints, world = mirror_keypoints_2d(keypoints, width), mirror_points(world)
        out = self.models.regress_keypoints(keypoints[None], world[None])
        translation = cam_crop_to_full(
            out["cam"][0],
            out["crop_center"][0],
            out["crop_size"][0],
            np.array([width, height], float),
            focal,
        )
        right = HandParams(
            out["global_orient"][0].reshape(3, 3), out["hand_pose"][0], out["betas"][0], translation
        )
        return right.mirrored() if side == "left" else right

    def texture_and_overlay(
        self,
        result: Reconstruction,
        image: np.ndarray,
        texture: bool,
        overlay: bool,
        timer: StageTimer,
        small: np.ndarray | None = None,
        texels: TexelMemory | None = None,
        complete: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
        shade: bool = False,
        on_view: Callable[[RenderView], None] | None = None,
    ) -> Reconstruction:
        """Steps 3-6 for a placed mesh: rasterize, back-project, complete, keep the observed
        texels, overlay (what `texture`/`overlay` ask; an overlay needs the texture).

        With `texels` (a video track's memory), the kept texels of this photo go into it and
        both the completer and the kept texels use what it returns instead; `complete`
        replaces `self.complete`. `shade`: shade the mesh's pixels (`pixel_shade`) for an
        overlay drawn later, as the overlay itself does. `on_view`: called with the view before
        the completer runs."""
        if not (texture or overlay):
            return result
        width, height = result.image_size
        verts_cam, faces, faces_uv = result.vertices, result.faces, result.faces_uv
        if small is None:
            with timer.stage("downscale"):
                small = self.downscale(image)
        with timer.stage("rasterize"):
            k = intrinsics(result.focal_length[0], result.principal_point)
            view = self.render_view(small, verts_cam, faces, k, (width, height))
        result.view = view
        with timer.stage("back_project"):
            uv, rgb = self.samples(view, faces_uv)
            inner = self.inner_samples(view)
            if self.skin_filter:  # background where the fitted mesh overhangs the hand
                on_skin = skin_samples(rgb)
                uv, rgb, inner = uv[on_skin], rgb[on_skin], inner[on_skin]
            kept_uv, kept_rgb = uv[inner], rgb[inner]
        if texels is not None:
            with timer.stage("texel_memory"):
                uv, rgb = kept_uv, kept_rgb = texels(kept_uv, kept_rgb)
        keep = subsample(len(uv), self.texture_samples)
        result.samples = len(keep)
        # The photo's own texels do not depend on the completer: worked out on a helper
        # thread while it runs (onnxruntime leaves a core idle often enough that this hides
        # their ~2 ms instead of slowing the completer; measured here), blended in after.
        observed = (
            self._helper.submit(self.observed_texels, kept_uv, kept_rgb)
            if self.keep_observed
            else None
        )
        # So is the overlay's shading.
        shading = (
            self._helper.submit(self.pixel_shade, view, verts_cam, faces)
            if overlay or shade
            else None
        )
        if on_view is not None:  # now: the completer leaves the GIL to what it starts
            on_view(view)
        with timer.stage("completer"):
            result.texture = (complete or self.complete)(uv[keep], rgb[keep])
        if shading is not None:
            shading.result()  # cached on the view
        if observed is not None:
            with timer.stage("keep_observed"):
                result.texture = blend_observed(result.texture, *observed.result())
        if overlay:
            with timer.stage("overlay"):
                result.overlay = self.overlay(view, verts_cam, faces, faces_uv, result.texture)
        return result

    def observed_texels(self, uv: np.ndarray, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`handtex.observed_texture` of the kept samples (L, 2), (L, 3), its confidence (T, T)
        already zero off the hand's UV layout (`blend_observed`'s uv_mask): what the blend
        needs that the completer's texture does not change."""
        observed, confidence = observed_texture(uv, rgb, self.models.texture_size)
        return observed, confidence if self.uv_mask is None else confidence * self.uv_mask

    def downscale(self, image: np.ndarray) -> np.ndarray:
        """The photo with its longer side at most `render_max_side` (antialiased)."""
        height, width = image.shape[:2]
        longest = max(width, height)
        scale = 1.0 if self.render_max_side <= 0 else min(1.0, self.render_max_side / longest)
        w, h = max(1, round(width * scale)), max(1, round(height * scale))
        if (w, h) == (width, height):
            return image
        # reducing_gap=1: box-average by the integer part of the factor, then resample the
        # rest (2.5x faster on a 12 MP photo than one antialiased bilinear pass; both are
        # area averages, so the sampled colours are the same to within a level or two).
        small = Image.fromarray(image).resize((w, h), Image.Resampling.BILINEAR, reducing_gap=1.0)
        return np.asarray(small)

    def render_view(
        self,
        image: np.ndarray,
        verts_cam: np.ndarray,
        faces: np.ndarray,
        k_full: np.ndarray,
        full_size: tuple[int, int] | None = None,
    ) -> RenderView:
        """Rasterize the mesh in its window of `image`, a photo of `full_size` (W, H)
        downscaled (`downscale`; default: not downscaled), whose camera is `k_full`."""
        height, width = image.shape[:2]
        full_w, full_h = full_size or (width, height)
        w, h = width, height
        sx, sy = w / full_w, h / full_h
        k = k_full.copy()
        k[0] *= sx
        k[1] *= sy
        screen = project(verts_cam, k)
        front = (verts_cam[:, 2] > NEAR) & np.isfinite(screen).all(1)
        empty = RenderView(image, k, (0, 0, 0, 0), None, (sx, sy))
        if not front.any():
            return empty
        # A margin of background around the silhouette, so that eroding it inside the window
        # gives what eroding it in the whole image gives (outside the window is foreground
        # to `visible_mask`, as outside the image is).
        margin = max(ERODE, OBSERVED_ERODE) + 1
        lo = screen[front, :2].min(0) - margin
        hi = screen[front, :2].max(0) + margin
        x0, y0 = (int(max(0, math.floor(v))) for v in lo)
        x1, y1 = int(min(w, math.ceil(hi[0]) + 1)), int(min(h, math.ceil(hi[1]) + 1))
        if x1 <= x0 or y1 <= y0:
            return empty
        screen[:, 0] -= x0
        screen[:, 1] -= y0
        frags = rasterize(screen, faces, (y1 - y0, x1 - x0), near=NEAR, cull_backfaces=True)
        return RenderView(image, k, (x0, y0, x1, y1), frags, (sx, sy))

    def pixel_uv(self, view: RenderView, faces_uv: np.ndarray) -> np.ndarray:
        """(L, 2) UV at each of `view.foreground`'s pixels, interpolated once per view (and
        per `faces_uv`, which goes with the faces the view was rasterized with)."""
        if view._uv is None or view._uv[0] is not faces_uv:
            ys, xs, _ = view.foreground
            uv = (
                np.zeros((0, 2))
                if view.frags is None
                else interpolate_at(self.uvs[faces_uv], view.frags.face_id, view.frags.bary, ys, xs)
            )
            view._uv = (faces_uv, uv)
        return view._uv[1]

    def samples(
        self, view: RenderView, faces_uv: np.ndarray, erode: int = ERODE
    ) -> tuple[np.ndarray, np.ndarray]:
        """(L, 2) uv and (L, 3) rgb in [0, 1] of every visible pixel (`back_project`'s
        definition: row-major, eroded by `erode`)."""
        ys, xs, inside = view.foreground
        keep = inside > erode
        uv = self.pixel_uv(view, faces_uv)[keep]
        pixels = view.image.reshape(-1, view.image.shape[-1])
        rgb = pixels[view.pixels[keep]].astype(np.float64) / 255.0
        return uv, rgb

    def inner_samples(self, view: RenderView) -> np.ndarray:
        """(L,) bool over `samples(view, ...)`'s pixels: those farther than `OBSERVED_ERODE`
        inside the silhouette, whose colours are kept in the texture (both lists are
        row-major over the window, the inner set within the outer one, so the samples
        already interpolated are picked instead of back-projecting the view again)."""
        inside = view.foreground[2]
        return inside[inside > ERODE] > OBSERVED_ERODE

    # -- the completer -----------------------------------------------------------------------

    def complete(self, uv: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        """(L, 2) uv in [0, 1]^2 and (L, 3) rgb in [0, 1] -> (T, T, 3) texture in [0, 1].

        L = 0 sends one padding sample: the completer's null token alone, i.e. its prior."""
        if len(uv) == 0:
            uv, rgb, valid = np.full((1, 2), 0.5), np.zeros((1, 3)), np.zeros(1, bool)
        else:
            valid = np.ones(len(uv), bool)
        texture = self.models.complete(uv[None], rgb[None], valid[None])[0]
        # (T, T, 3) laid out row-major: what follows (keep_observed, the overlay's lookups,
        # the PNG) runs 2-3x slower on the transposed view of the network's (3, T, T). The
        # planes are interleaved by OpenCV's merge (8x numpy's transposing copy).
        texture = cv2.merge(list(texture))
        return np.clip(texture, 0.0, 1.0, out=texture)

    # -- the overlay -------------------------------------------------------------------------

    def overlay(
        self,
        view: RenderView,
        verts_cam: np.ndarray,
        faces: np.ndarray,
        faces_uv: np.ndarray,
        texture: np.ndarray,
    ) -> np.ndarray:
        """(h, w, 3) uint8: the render-scale photo with the shaded, textured mesh on top."""
        out = view.image.copy()
        self.draw_overlay(out, view, verts_cam, faces, faces_uv, texture)
        return out

    def pixel_shade(self, view: RenderView, verts_cam: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """(L, 1) the overlay's Lambert shading at `view.foreground`'s pixels, once per view.

        Light from the camera: the surface faces it where its normal points towards -z.
        Shaded per vertex and interpolated (Gouraud): a hand's faces span a few pixels here,
        so this looks the same as shading each pixel's normal, at a third the cost."""
        if view._shade is None:
            ys, xs, _ = view.foreground
            if view.frags is None:
                view._shade = np.zeros((0, 1))
            else:
                lambert = np.clip(-vertex_normals(verts_cam, faces)[:, 2:], 0.0, 1.0)
                view._shade = interpolate_at(
                    AMBIENT + DIFFUSE * lambert, view.frags.face_id, view.frags.bary, ys, xs, faces
                )
        return view._shade

    @staticmethod
    def drawn_rows(views: Sequence[RenderView | None]) -> tuple[int, int]:
        """The rows [r0, r1) the hands of `views` are drawn on in their shared overlay, (0, 0)
        when none: the overlay's other rows are the render-scale photo's own."""
        spans = [v.rows for v in views if v is not None and v.rows[1] > v.rows[0]]
        return (min(a for a, _ in spans), max(b for _, b in spans)) if spans else (0, 0)

    @staticmethod
    def expected_rows(
        found: Sequence[Hand], image_size: tuple[int, int], height: int
    ) -> tuple[int, int]:
        """A guess, before any mesh is made, of `drawn_rows` in a render-scale photo `height`
        rows high of a (W, H) photo: each hand's keypoints' box grown by `MESH_REACH` of its
        longer side. (0, 0) when there is no hand."""
        if not found:
            return (0, 0)
        scale = height / image_size[1]
        boxes = np.stack([h.bbox for h in found])
        reach = MESH_REACH * (boxes[:, 2:] - boxes[:, :2]).max(1)
        r0 = math.floor(scale * float((boxes[:, 1] - reach).min()))
        r1 = math.ceil(scale * float((boxes[:, 3] + reach).max())) + 1
        return (min(max(0, r0), height), min(max(0, r1), height))

    def draw_overlay(
        self,
        out: np.ndarray,
        view: RenderView,
        verts_cam: np.ndarray,
        faces: np.ndarray,
        faces_uv: np.ndarray,
        texture: np.ndarray,
    ) -> None:
        """Blend the shaded, textured mesh of `view` into `out` (h, w, 3) uint8, C-contiguous
        (`view.image`'s size), in place."""
        if not out.flags.c_contiguous or out.shape != view.image.shape:
            raise ValueError(f"out: expected a C-contiguous {view.image.shape} image")
        if len(view.pixels) == 0:
            return
        colour = sample_texture(texture, self.pixel_uv(view, faces_uv))
        lit = np.clip(colour * self.pixel_shade(view, verts_cam, faces), 0.0, 1.0) * 255.0
        pixels = out.reshape(-1, out.shape[-1])  # a view of `out`: it is contiguous
        a = self.overlay_alpha
        pixels[view.pixels] = np.round(a * lit + (1.0 - a) * pixels[view.pixels])
