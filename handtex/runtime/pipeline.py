"""Photo (+ hand box) -> hands: mesh, camera, MANO parameters, completed texture, overlay.

Numpy only; the steps (find the hands, fit or regress each mesh, rasterize it, back-project
the visible pixels, complete the texture, keep the observed texels, draw the overlay) and
their conventions are written out in docs/pipeline.md. `Pipeline` holds the loaded models
and the settings; each step is timed by the caller's `StageTimer`.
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

from handtex.back_project import background_distance
from handtex.blas import limit_blas_threads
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
from handtex.fit_correction import FitCorrection, load_fit_correction
from handtex.frontend.pipeline import FrontEndSettings, Hand, HandFrontEnd
from handtex.hand_layer import matrix_to_axis_angle
from handtex.lighting import (
    Lighting,
    UVSurface,
    delight,
)
from handtex.mesh import vertex_normals
from handtex.mirror import mirror_faces, mirror_keypoints_2d, mirror_points, mirror_rotmat
from handtex.observed_texture import blend_observed, observed_texture
from handtex.raster import Fragments, interpolate_at, project, rasterize, sample_texture
from handtex.runtime.errors import BadInput, NoHandFound
from handtex.runtime.models import Models
from handtex.texture_quality import skin_samples

SIDES = ("right", "left")
LIGHTING_SAMPLES = 5000  # kept samples the lighting is fitted to (9 unknowns)
SIDE_CHOICES = ("auto", *SIDES)  # auto: the landmark network's handedness
HANDS_CHOICES = ("one", "all")  # one: the given box or the most confident hand
# How the mesh is made from a found hand: "fit" our hand model to the front end's keypoints
# and world landmarks (handtex.fit), or "regressor": regressor.onnx on HaMeR's crop alone.
MESH_CHOICES = ("fit", "regressor")
ERODE = 1  # the fine-tuning loss's choice (training.photometric): edge pixels mix colours
# The texels kept from the photo come from farther inside the silhouette: where the fitted
# mesh overhangs the hand's outline by a pixel or two, its edge would carry background.
OBSERVED_ERODE = 3
# A sample whose surface is seen at more than acos(GRAZING_COS) ~ 75 degrees from its
# viewing ray is dropped: there one pixel spans many texels, and a mesh that sits a little
# off the hand puts background colours there (issue 23's fridge streaks). 0 keeps all.
GRAZING_COS = 0.25
NEAR = 1e-3  # metres; vertices closer than this to the camera are not drawn
AMBIENT, DIFFUSE = 0.55, 0.45
# How far a fitted mesh may be drawn past its keypoints' box, as a share of the box's longer
# side (what the real photos reach: bench/results/real.md, "mesh reach": 9 in 10 within
# 0.347 since issue 24's fit, 0.271 before it). The HTTP door starts the overlay's PNG on
# the rows beyond it before the fit (`expected_rows`); a mesh that reaches farther costs only
# the re-encoding of the rows it reached.
MESH_REACH = 0.35
BBOX_MAX_SCALE = 8.0  # a box more than this many photo sides across is not a hand box
# Visible pixels /reconstruct gives the completer (a seeded uniform subsample). Why 3000 (was
# 4000; issue 25): /reconstruct's completer stage p50 29.1 -> 26.1 ms on the dev photos
# (bench/results/service.md), while the hidden cells' L1 moved by +0.02 levels on the dev
# photos and +0.05 on 40 renders (bench/results/texture_real_samples*.md); fewer than 3000
# saves little more (the decoder and head are most of the graph). The texture returned keeps
# every observed texel either way.
TEXTURE_SAMPLES = 3000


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
        side: "right" or "left". image_size: (W, H). bbox: (4,) the box reported, x1, y1,
            x2, y2: the caller's, else the keypoints' (`Hand.bbox`), else (`regress_hand`
            without a box) the box whose HaMeR crop is the photo's centred square.
        vertices: (V, 3) camera frame. faces, faces_uv: (F, 3), CCW from outside (mirrored
            winding for left hands). uvs: (Vt, 2), v up.
        joints: (21, 3) camera frame, OpenPose order. keypoints_2d: (21, 2) image pixels.
        focal_length: (fx, fy); principal_point: (cx, cy); translation: (3,) added to the
            model-frame mesh to place it in the camera.
        global_orient: (3,) axis-angle; hand_pose: (15, 3) axis-angle, MANO order; betas (10,).
        texture: (T, T, 3) float in [0, 1] or None. overlay: (h, w, 3) uint8 or None.
        texture_samples: visible pixels given to the completer.
        albedo: (T, T, 3) the texture with the photo's fitted lighting divided out, or None
            (`Completed.albedo`). lighting: that lighting (`handtex.lighting.Lighting`), or
            None when not de-lit.
        hand: what the front end saw (landmarks, presence, handedness), None without it.
        fit: the fit's result (residuals, iterations) when the mesh was fitted.
        view: where the mesh is in the downscaled photo (for a shared overlay), or None.
        textured: what `Pipeline.texture_hand` read and made of `view`, or None.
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
    texture_samples: int = 0
    albedo: np.ndarray | None = None
    lighting: Lighting | None = None
    hand: Hand | None = None
    fit: FitResult | None = field(default=None, repr=False)
    view: RenderView | None = field(default=None, repr=False)
    textured: HandTexture | None = field(default=None, repr=False)
    timings_ms: dict[str, float] = field(default_factory=dict)


# A caller's memory of what earlier photos showed of one hand (a video track):
# (uv (L, 2), rgb (L, 3)) of this photo's kept texels -> the samples to complete from and
# keep, e.g. every texel seen so far (service.batch.texture_memory).
TexelMemory = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class HandTexture:
    """One hand's texture from the pixels of its view (`Pipeline.texture_hand`).

    Attributes:
        texture: (T, T, 3) float in [0, 1], row 0 at v = 1.
        samples: how many visible pixels the completer read.
        uv: (L, 2) UV at the view's foreground pixels (`RenderView.foreground`).
        shade: (L, 1) the overlay's shading at those pixels, or None when not asked for.
        albedo: (T, T, 3) the texture de-lit (`Completed.albedo`). lighting: its lighting or
            None (`Completed.lighting`).
    """

    texture: np.ndarray
    samples: int
    uv: np.ndarray
    shade: np.ndarray | None = None
    albedo: np.ndarray | None = None
    lighting: Lighting | None = None


@dataclass
class Completed:
    """A texture completed from samples (`Pipeline.complete_samples`).

    Attributes:
        texture: (T, T, 3) in [0, 1], lit as the photo is (row 0 at v = 1).
        albedo: (T, T, 3) the same with the seen texels' fitted lighting divided out
            (`handtex.lighting`'s scale: the skin under its median light), or None when no
            normals were given.
        lighting: the fitted lighting, or None.
        samples: how many samples the completer read.
        raw: (T, T, 3) the completer's own output, before the observed texels are blended
            in (what the texture benchmarks score as "raw").
    """

    texture: np.ndarray
    albedo: np.ndarray | None
    lighting: Lighting | None
    samples: int
    raw: np.ndarray


@dataclass
class HandsResult:
    """Every hand reconstructed from one photo (`Pipeline.reconstruct_hands`, or a door's
    own sequence of its steps).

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
        BadInput: not finite, empty, absurdly large, or outside the photo.
    """
    bbox = np.asarray(bbox, np.float64).reshape(-1)
    text = ",".join(f"{v:g}" for v in bbox)
    if bbox.shape != (4,) or not np.isfinite(bbox).all():
        raise BadInput(f"bbox: expected 4 finite numbers x1,y1,x2,y2, got {text!r}")
    x1, y1, x2, y2 = bbox
    if x2 - x1 < 1 or y2 - y1 < 1:
        raise BadInput(
            f"bbox: x2 must exceed x1 and y2 exceed y1 by at least one "
            f"pixel (x1,y1,x2,y2 = {text})",
        )
    w, h = image_size
    if x2 <= 0 or y2 <= 0 or x1 >= w or y1 >= h:
        raise BadInput(
            f"bbox {text} lies outside the {w}x{h} image; give the hand's "
            "box in the image's pixels (x right, y down)",
        )
    if max(x2 - x1, y2 - y1) > BBOX_MAX_SCALE * max(w, h):
        raise BadInput(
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


def check_choice(name: str, value: str, choices: Sequence[str]) -> str:
    """`value` if it is one of `choices`, else `BadInput` naming them ("side: expected
    'auto', 'right' or 'left', got 'up'")."""
    if value not in choices:
        quoted = [repr(c) for c in choices]
        listed = ", ".join(quoted[:-1]) + f" or {quoted[-1]}" if len(quoted) > 1 else quoted[0]
        raise BadInput(f"{name}: expected {listed}, got {value!r}")
    return value


def hand_side(hand: Hand, side: str) -> str:
    """The side to reconstruct a found hand as: its handedness for "auto", else `side`."""
    return hand.side if side == "auto" else side


def size_of(image: np.ndarray) -> tuple[int, int]:
    """(W, H) of an (H, W, ...) image."""
    return int(image.shape[1]), int(image.shape[0])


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
    of one view, `foreground` (computed once per view, from its own fragments).
    """

    image: np.ndarray
    k: np.ndarray
    window: tuple[int, int, int, int]
    frags: Fragments | None
    scale: tuple[float, float]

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
        texture_samples: int = TEXTURE_SAMPLES,
        render_max_side: int = 1280,
        overlay_alpha: float = 0.8,
        concurrency: int = 2,
        keep_observed: bool = True,
        mesh: str = "fit",
        skin_filter: bool = True,
        grazing_cos: float = GRAZING_COS,
        frontend: FrontEndSettings | None = None,
        fit_correction: FitCorrection | None = None,
    ):
        if mesh not in MESH_CHOICES:
            raise ValueError(f"mesh: expected one of {MESH_CHOICES}, got {mesh!r}")
        # numpy's BLAS on one thread: the fit's small solves only wait on a second one
        # while onnxruntime keeps the other core busy (handtex.blas; process-wide).
        limit_blas_threads()
        self.models = models
        self.keep_observed = keep_observed
        # Drop back-projected samples whose colour is far from the hand's own skin
        # (`handtex.texture_quality.skin_samples`; issue 23, bench/results/texture_real.md).
        self.skin_filter = skin_filter
        self.grazing_cos = grazing_cos  # samples seen more obliquely are dropped
        self.mesh = mesh
        # The fit's corrections of the landmark network, learned on renders
        # (handtex.fit_correction): the model folder's fit_correction.npz unless given.
        self.fit_correction = fit_correction or load_fit_correction(
            models.regressor_file.path.parent, models.asset.sha256
        )
        self.fitter = HandFitter(
            models.asset, definition_offsets=self.fit_correction.definition_offsets
        )
        self.texture_samples = texture_samples
        self.render_max_side = render_max_side
        self.overlay_alpha = overlay_alpha
        self._slots = threading.BoundedSemaphore(concurrency)
        # One helper thread per request computed at once (`texture_hand`).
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
        pose = getattr(models.frontend, "pose", None)
        if pose is not None:  # the body networks, one stage (`handtex.frontend.pose`)
            pose = type(pose)(*(self._timed("pose_networks", m) for m in vars(pose).values()))
        self.frontend = HandFrontEnd(
            self._timed("palm_detector", models.frontend.palm),
            self._timed("landmark_network", models.frontend.landmarks),
            frontend,
            pose,
        )

    @cached_property
    def surface(self) -> UVSurface | None:
        """Texel -> (face, barycentrics) of the completer's texture, for the posed normals
        the lighting is fitted to (`handtex.lighting`); None when its size is not the
        asset's layout. Built on first use (about 0.6 s)."""
        if self.uv_mask is None:
            return None
        faces, faces_uv = self._topology["right"]
        return UVSurface(self.uvs, faces_uv, faces, self.models.texture_size)

    @contextmanager
    def slot(self, timer: StageTimer) -> Iterator[None]:
        """Hold one of the `concurrency` compute slots (time spent waiting: stage `queue`),
        counted as computing in `models.traffic` (what decides whether sessions spin)."""
        with timer.stage("queue"):
            self._slots.acquire()
        try:
            with self.models.traffic.request():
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
        check_choice("hands", hands, HANDS_CHOICES)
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
                # One hand wanted: the tile passes run only when the photo shows none.
                found = self.frontend.detect_hands(image, wanted=1 if hands == "one" else None)
        finally:
            self._local.timer = None
        spent = 1000.0 * (time.perf_counter() - start)
        timer.add("frontend", spent - sum(networks.ms.values()))
        timer.merge(networks)
        if box is not None:
            return found
        if not found and hands == "one":
            raise NoHandFound(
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
        albedo: bool = False,
    ) -> HandsResult:
        """Every step for every hand `find_hands` gives, one overlay with all of them: the
        plain sequence of the steps below, for callers that need nothing between them (the
        batch door's photos, the benchmarks). The HTTP door sequences the same steps itself
        to encode between them (service.reconstruct).

        Args:
            image: (H, W, 3) uint8 RGB photo.
            side: "auto" (each hand's handedness), "right" or "left" (every hand).
            bbox: (4,) the hand's box x1, y1, x2, y2 in pixels, or None to detect.
            hands: "one" or "all". texture, overlay, albedo: what to return (an overlay is
                drawn with the texture, which is then computed either way; the albedo is
                the texture de-lit, `complete_samples`).
        """
        check_choice("side", side, SIDE_CHOICES)
        timer = timer or StageTimer()
        found = self.find_hands(image, bbox, hands, timer)
        textured = texture or overlay or albedo
        small = self.timed_downscale(image, timer) if textured and found else None
        recs = []
        for hand in found:
            own = StageTimer()
            rec = self.place_hand(image, hand, hand_side(hand, side), bbox, own)
            if small is not None:
                view = self.render(small, rec, own)
                done = self.texture_hand(view, rec, own, shade=overlay, albedo=albedo)
                self.add_texture(rec, view, done)
            rec.timings_ms = own.total()
            timer.merge(own)
            recs.append(rec)
        result = HandsResult(size_of(image), recs)
        if overlay:
            with timer.stage("overlay"):
                canvas = (small if small is not None else self.downscale(image)).copy()
                result.overlay = self.composite(canvas, recs)
            if len(recs) == 1:
                recs[0].overlay = result.overlay
        if not texture:
            for rec in recs:
                rec.texture = rec.albedo = None
        return result

    # -- placing a hand: fit or regressor ----------------------------------------------------

    def place_hand(
        self,
        image: np.ndarray,
        hand: Hand,
        side: str,
        bbox: np.ndarray | None = None,
        timer: StageTimer | None = None,
    ) -> Reconstruction:
        """The mesh of one found hand in the photo's camera, by this pipeline's `mesh`: fitted
        to the front end's keypoints (`fit_hand`, `fitted_hand`) or regressed from HaMeR's
        crop of the box (`regress_hand`; the caller's box, else the keypoints')."""
        if self.mesh == "fit":
            size = size_of(image)
            fitted = self.fit_hand(hand, side, size, timer=timer)
            return self.fitted_hand(fitted, hand, side, size, bbox)
        rec = self.regress_hand(image, side, bbox if bbox is not None else hand.bbox, timer)
        rec.hand = hand
        return rec

    def fit_hand(
        self,
        hand: Hand,
        side: str,
        image_size: tuple[int, int],
        init: HandParams | None = None,
        timer: StageTimer | None = None,
    ) -> FitResult:
        """Our hand fitted to the front end's 2D keypoints and metric world landmarks
        (`handtex.fit`) in HaMeR's full-image camera of a (W, H) photo, started from `init`
        (e.g. a video's previous frame), else from the keypoint regressor when the model
        folder has one, else from the landmarks alone."""
        check_choice("side", side, SIDES)
        timer = timer or StageTimer()
        focal, _, k = self.full_camera(image_size)
        if init is None and self.models.keypoint_session is not None:
            with timer.stage("keypoint_regressor"):
                init = self.keypoint_init(hand, side, image_size, focal)
        with timer.stage("fit"):
            # box_side: the fit's default, the keypoints' box, which is `hand.bbox`
            return self.fitter.fit(
                hand.keypoints, k, world=self.fit_world(hand, side), side=side, init=init
            )

    def fit_world(self, hand: Hand, side: str) -> np.ndarray:
        """The world landmarks (21, 3) the fit matches: the hand's crops' fused, their depth
        blended with the image landmarks' where the correction says so
        (`FitCorrection.fused_world`), and corrected (`FitCorrection.correct_world`),
        centred; the final crop's alone for a hand without its crops' readings (e.g. a
        caller's `Hand`)."""
        corr = self.fit_correction
        world = corr.fused_world(
            hand.world_landmarks,
            hand.landmarks,
            crop_world=hand.crop_world,
            crop_landmarks=hand.crop_landmarks,
            crop_presence=hand.crop_presence,
        )
        return corr.correct_world(world, side)

    def fitted_hand(
        self,
        fitted: FitResult,
        hand: Hand,
        side: str,
        image_size: tuple[int, int],
        bbox: np.ndarray | None = None,
    ) -> Reconstruction:
        """The `Reconstruction` of a fit (`fit_hand`, perhaps smoothed since): `bbox` is the
        box reported, the caller's, or None for the keypoints' box."""
        box = check_bbox(bbox, image_size) if bbox is not None else hand.bbox
        focal, principal, _ = self.full_camera(image_size)
        faces, faces_uv = self.topology(side)
        return Reconstruction(
            side=side,
            image_size=image_size,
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

    def regress_hand(
        self,
        image: np.ndarray,
        side: str = "right",
        bbox: np.ndarray | None = None,
        timer: StageTimer | None = None,
    ) -> Reconstruction:
        """The image regressor's mesh (`regressor.onnx`, HaMeR's BaseNet; `mesh="regressor"`)
        for one hand of known side and box on an (H, W, 3) uint8 RGB photo: HaMeR's crop of
        `bbox`, or without one the photo's centred square, side max(W, H)."""
        check_choice("side", side, SIDES)
        timer = timer or StageTimer()
        width, height = size = size_of(image)
        models = self.models
        left = side == "left"
        with timer.stage("crop"):
            box = hand_box(bbox, size)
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
            focal, principal, _ = self.full_camera(size)
            translation = cam_crop_to_full(
                cam,
                np.asarray(centre, np.float64),
                np.float64(crop_side),
                np.array([width, height], np.float64),
                focal,
            )
            verts_cam, joints_cam = verts + translation, joints + translation
            keypoints = perspective_projection(joints_cam, np.float64(focal), np.array(principal))
            faces, faces_uv = self.topology(side)
        return Reconstruction(
            side=side,
            image_size=size,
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
            global_orient=matrix_to_axis_angle(orient).reshape(3),
            hand_pose=matrix_to_axis_angle(pose),
            betas=out["betas"][0],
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

    # -- texturing a placed hand: render, back-project, complete, keep the observed ----------

    def timed_downscale(self, image: np.ndarray, timer: StageTimer) -> np.ndarray:
        """`downscale` as stage `downscale`."""
        with timer.stage("downscale"):
            return self.downscale(image)

    def render(
        self, small: np.ndarray, rec: Reconstruction, timer: StageTimer | None = None
    ) -> RenderView:
        """`rec`'s mesh rasterized in `small`, its photo `downscale`d (stage `rasterize`)."""
        with (timer or StageTimer()).stage("rasterize"):
            k = intrinsics(rec.focal_length[0], rec.principal_point)
            return self.render_view(small, rec.vertices, rec.faces, k, rec.image_size)

    def texture_hand(
        self,
        view: RenderView,
        rec: Reconstruction,
        timer: StageTimer | None = None,
        shade: bool = False,
        texels: TexelMemory | None = None,
        complete: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
        albedo: bool = False,
    ) -> HandTexture:
        """The texture of a placed hand from the pixels of its `view`: back-project, complete,
        keep the observed texels (what `keep_observed` asks); with `shade`, also the shading
        its overlay needs (`pixel_shade`), and with `albedo` the photo's lighting and the
        texture without it (`complete_samples`), both worked out while the completer runs.

        With `texels` (a video track's memory), the kept texels of this photo go into it and
        both the completer and the kept texels use what it returns instead; `complete`
        replaces `self.complete` (e.g. a track's, which completes every few frames only)."""
        timer = timer or StageTimer()
        with timer.stage("back_project"):
            view_uv = self.pixel_uv(view, rec.faces_uv)
            uv, rgb = self.back_project(view, view_uv)
            inner = self.inner_samples(view)
            # The mesh's vertex normals, once for the grazing filter and the overlay's shading.
            normals_v = (
                vertex_normals(rec.vertices, rec.faces) if self.grazing_cos > 0 or shade else None
            )
            if self.grazing_cos > 0:
                facing = self.facing(view, rec, normals=normals_v) >= self.grazing_cos
                uv, rgb, inner = uv[facing], rgb[facing], inner[facing]
            if self.skin_filter:  # background where the fitted mesh overhangs the hand
                on_skin = skin_samples(rgb)
                uv, rgb, inner = uv[on_skin], rgb[on_skin], inner[on_skin]
        normals = None
        if albedo and self.surface is not None:
            with timer.stage("lighting"):
                normals = self.surface.texel_normals(rec.vertices, rec.faces)
        shading = (
            self._helper.submit(self.pixel_shade, view, rec.vertices, rec.faces, normals_v)
            if shade
            else None
        )
        done = self.complete_samples(
            uv, rgb, normals, kept=inner, texels=texels, complete=complete, timer=timer
        )
        view_shade = shading.result() if shading is not None else None
        return HandTexture(
            done.texture, done.samples, view_uv, view_shade, done.albedo, done.lighting
        )

    def complete_samples(
        self,
        uv: np.ndarray,
        rgb: np.ndarray,
        normals: np.ndarray | None = None,
        kept: np.ndarray | None = None,
        texels: TexelMemory | None = None,
        complete: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
        seed: int = 0,
        timer: StageTimer | None = None,
    ) -> Completed:
        """A whole texture from one photo's samples uv (L, 2), rgb (L, 3) in [0, 1].

        A seeded subsample of `texture_samples` is completed (`complete`, default
        `self.complete`) and the kept samples' texels blended in (`handtex.observed_texture`)
        when `keep_observed`. `texels` (a video track's memory), if given, takes the kept
        samples and returns those to use.

        With the texel `normals` (T, T, 3) of the posed mesh (`UVSurface.texel_normals`), the
        photo's lighting is also fitted to the kept samples (`handtex.lighting`) and the
        albedo is the completed texture with the kept texels de-lit: seen skin without its
        shading, the rest the completer's colour (it predicts the skin under the photo's
        typical light, which is the albedo's scale). Completing in albedo instead was
        measured and does not do better on real photos (bench/results/texture_real_delight.md).

        kept: (L,) bool, the samples whose colours the texture keeps (default: all).
        """
        timer = timer or StageTimer()
        kept = np.ones(len(uv), bool) if kept is None else kept
        kept_uv, kept_rgb = uv[kept], rgb[kept]
        if texels is not None:
            with timer.stage("texel_memory"):
                uv, rgb = kept_uv, kept_rgb = texels(kept_uv, kept_rgb)
        keep = subsample(len(uv), self.texture_samples, seed)
        with timer.stage("completer"):
            # Begun before the helper jobs below: the graph's fills go first to their threads
            # (`Models.start_complete`), or without the completer's parts its feed is built
            # now, numpy work that holds the GIL (after the helper starts the two would take
            # turns: with the extended surface fill and spinning "never", the stage's p50
            # 50.3 ms against 47.5 so).
            finish = None if complete is not None else self.start_complete(uv[keep], rgb[keep])
            # The photo's own texels (and its lighting) do not depend on the completer:
            # worked out on a helper thread while its graph runs (onnxruntime releases the
            # GIL and leaves a core idle often enough that this hides their ~2 ms).
            observed = (
                self._helper.submit(self.observed_texels, kept_uv, kept_rgb)
                if self.keep_observed
                else None
            )
            delit = (
                None
                if normals is None
                else self._helper.submit(self.delit_texels, kept_uv, kept_rgb, normals, seed)
            )
            raw = complete(uv[keep], rgb[keep]) if finish is None else finish()
        texture, albedo, lighting = raw, None, None
        with timer.stage("keep_observed"):
            if observed is not None:
                texture = blend_observed(raw, *observed.result())
            if delit is not None:
                lighting, seen = delit.result()
                albedo = blend_observed(raw, *seen)
        return Completed(texture, albedo, lighting, len(keep), raw)

    def delit_texels(
        self, uv: np.ndarray, rgb: np.ndarray, normals: np.ndarray, seed: int = 0
    ) -> tuple[Lighting, tuple[np.ndarray, np.ndarray]]:
        """The lighting fitted to samples uv (L, 2), rgb (L, 3) on texel `normals` (at most
        `LIGHTING_SAMPLES` of them), and `observed_texels` of their de-lit colours."""
        lighting, albedo = delight(normals, uv, rgb, subsample(len(uv), LIGHTING_SAMPLES, seed))
        return lighting, self.observed_texels(uv, albedo)

    @staticmethod
    def add_texture(rec: Reconstruction, view: RenderView, textured: HandTexture) -> None:
        """Keep a hand's `texture_hand` result and view on its `Reconstruction`."""
        rec.view, rec.textured = view, textured
        rec.texture, rec.texture_samples = textured.texture, textured.samples
        rec.albedo, rec.lighting = textured.albedo, textured.lighting

    def composite(self, canvas: np.ndarray, recs: Sequence[Reconstruction]) -> np.ndarray:
        """Every textured hand of `recs` drawn into `canvas` (a copy of their render-scale
        photo, C-contiguous), far to near so a nearer hand covers a farther one; `canvas`."""
        for rec in sorted(recs, key=lambda r: -float(r.translation[2])):
            if rec.view is not None and rec.textured is not None:
                self.draw_overlay(canvas, rec.view, rec.textured)
        return canvas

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
        """(L, 2) UV at each of `view.foreground`'s pixels (`faces_uv` goes with the faces
        the view was rasterized with)."""
        if view.frags is None:
            return np.zeros((0, 2))
        ys, xs, _ = view.foreground
        return interpolate_at(self.uvs[faces_uv], view.frags.face_id, view.frags.bary, ys, xs)

    def back_project(
        self, view: RenderView, view_uv: np.ndarray, erode: int = ERODE
    ) -> tuple[np.ndarray, np.ndarray]:
        """(L, 2) uv and (L, 3) rgb in [0, 1] of every visible pixel (`back_project`'s
        definition: row-major, eroded by `erode`), from the view's `pixel_uv`."""
        ys, xs, inside = view.foreground
        keep = inside > erode
        pixels = view.image.reshape(-1, view.image.shape[-1])
        rgb = pixels[view.pixels[keep]].astype(np.float64) / 255.0
        return view_uv[keep], rgb

    def facing(
        self,
        view: RenderView,
        rec: Reconstruction,
        erode: int = ERODE,
        normals: np.ndarray | None = None,
    ) -> np.ndarray:
        """(L,) cosine between each `back_project(view, ..., erode)` pixel's surface normal
        (the mesh's vertex normals, interpolated; `normals` (V, 3) if already computed) and
        the ray back to the camera: 1 facing it, 0 at the silhouette's grazing angle."""
        if view.frags is None:
            return np.zeros(0)
        ys, xs, inside = view.foreground
        keep = inside > erode
        ys, xs = ys[keep], xs[keep]
        n = interpolate_at(
            vertex_normals(rec.vertices, rec.faces) if normals is None else normals,
            view.frags.face_id,
            view.frags.bary,
            ys,
            xs,
            rec.faces,
        )
        x0, y0 = view.window[:2]
        k = view.k
        ray = np.stack(
            [
                (xs + x0 + 0.5 - k[0, 2]) / k[0, 0],
                (ys + y0 + 0.5 - k[1, 2]) / k[1, 1],
                np.ones(len(xs)),
            ],
            1,
        )
        dot = -(n * ray).sum(1)
        return dot / np.maximum(np.linalg.norm(n, axis=1) * np.linalg.norm(ray, axis=1), 1e-12)

    def inner_samples(self, view: RenderView) -> np.ndarray:
        """(L,) bool over `back_project(view, ...)`'s pixels: those farther than `OBSERVED_ERODE`
        inside the silhouette, whose colours are kept in the texture (both lists are
        row-major over the window, the inner set within the outer one, so the samples
        already interpolated are picked instead of back-projecting the view again)."""
        inside = view.foreground[2]
        return inside[inside > ERODE] > OBSERVED_ERODE

    # -- the completer -----------------------------------------------------------------------

    def complete(self, uv: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        """(L, 2) uv in [0, 1]^2 and (L, 3) rgb in [0, 1] -> (T, T, 3) texture in [0, 1].

        L = 0 sends one padding sample: the completer's null token alone, i.e. its prior."""
        return self.start_complete(uv, rgb)()

    def start_complete(self, uv: np.ndarray, rgb: np.ndarray) -> Callable[[], np.ndarray]:
        """`complete` begun (`Models.start_complete`): returns the call that finishes it."""
        if len(uv) == 0:
            uv, rgb, valid = np.full((1, 2), 0.5), np.zeros((1, 3)), np.zeros(1, bool)
        else:
            valid = np.ones(len(uv), bool)
        finish = self.models.start_complete(uv[None], rgb[None], valid[None])

        def texture() -> np.ndarray:
            # (T, T, 3) laid out row-major: what follows (keep_observed, the overlay's
            # lookups, the PNG) runs 2-3x slower on the transposed view of the network's
            # (3, T, T). The planes are interleaved by OpenCV's merge (8x numpy's copy).
            out = cv2.merge(list(finish()[0]))
            return np.clip(out, 0.0, 1.0, out=out)

        return texture

    # -- the overlay -------------------------------------------------------------------------

    def pixel_shade(
        self,
        view: RenderView,
        verts_cam: np.ndarray,
        faces: np.ndarray,
        normals: np.ndarray | None = None,
    ) -> np.ndarray:
        """(L, 1) the overlay's Lambert shading at `view.foreground`'s pixels (`normals`
        (V, 3): the vertex normals of `verts_cam`, if already computed).

        Light from the camera: the surface faces it where its normal points towards -z.
        Shaded per vertex and interpolated (Gouraud): a hand's faces span a few pixels here,
        so this looks the same as shading each pixel's normal, at a third the cost."""
        if view.frags is None:
            return np.zeros((0, 1))
        ys, xs, _ = view.foreground
        if normals is None:
            normals = vertex_normals(verts_cam, faces)
        lambert = np.clip(-normals[:, 2:], 0.0, 1.0)
        return interpolate_at(
            AMBIENT + DIFFUSE * lambert, view.frags.face_id, view.frags.bary, ys, xs, faces
        )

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

    def draw_overlay(self, out: np.ndarray, view: RenderView, textured: HandTexture) -> None:
        """Blend the shaded, textured mesh of `view` into `out` (h, w, 3) uint8, C-contiguous
        (`view.image`'s size), in place; `textured` from `texture_hand(..., shade=True)`."""
        if not out.flags.c_contiguous or out.shape != view.image.shape:
            raise ValueError(f"out: expected a C-contiguous {view.image.shape} image")
        if len(view.pixels) == 0:
            return
        if textured.shade is None:
            raise ValueError("textured: no shading; texture the hand with shade=True")
        colour = sample_texture(textured.texture, textured.uv)
        lit = np.clip(colour * textured.shade, 0.0, 1.0) * 255.0
        pixels = out.reshape(-1, out.shape[-1])  # a view of `out`: it is contiguous
        a = self.overlay_alpha
        pixels[view.pixels] = np.round(a * lit + (1.0 - a) * pixels[view.pixels])
