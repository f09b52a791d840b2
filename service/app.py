"""The HTTP API: `create_app(settings)` builds the FastAPI app (ARCHITECTURE.md section 7).

Routes only parse and check input, call `service.pipeline`, and encode the result; every
refusal is a 4xx `{"detail": "..."}` that says what to fix (`service.errors`). Models load
and warm up in a background thread when the app starts, so /healthz answers at once and
/readyz turns 200 when the models are ready (requests before that get 503 + Retry-After).
Compute routes are plain `def`s: FastAPI runs them in its thread pool, the pipeline admits
`HANDTEX_CONCURRENCY` at a time, and onnxruntime sessions are shared (thread-safe).
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from contextlib import asynccontextmanager

import numpy as np
from fastapi import Depends, FastAPI
from fastapi.responses import JSONResponse, Response
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

import handtex
from service import errors
from service.config import Settings, env_name
from service.encode import (
    OverlayPNG,
    PendingPNG,
    TopologyCache,
    b64,
    hands_json,
    png_bytes,
    png_start,
    reconstruction_json,
    server_timing,
)
from service.errors import RequestError
from service.glb import hands_glb, reconstruction_glb
from service.images import decode_image
from service.limits import BodyLimitMiddleware, too_large_message
from service.metrics import Metrics, MetricsMiddleware
from service.models import ModelError, load_models
from service.pipeline import Pipeline, StageTimer
from service.schemas import (
    BBOX_RE,
    COMPLETE_TEXTURE_RESPONSES,
    GLB_MEDIA_TYPE,
    INCLUDE_CHOICES,
    READYZ_RESPONSES,
    RECONSTRUCT_RESPONSES,
    BboxForm,
    CompleteTextureRequest,
    FormatForm,
    HandsForm,
    HandsResponse,
    Health,
    ImageFile,
    IncludeForm,
    ReconstructResponse,
    SideForm,
    install_limits,
)

log = logging.getLogger(__name__)

DESCRIPTION = """\
Monocular 3D hand reconstruction with a learned texture prior, served by onnxruntime.

* `POST /reconstruct`: a photo (optionally the hand's box and side) -> per hand a mesh in
  the camera frame, joints, 2D keypoints, the landmark network's keypoints, camera,
  MANO-compatible parameters, the completed UV texture, and an overlay; hands are found by
  MediaPipe's palm detector unless a box is given (`hands=all`: every hand);
  `format=glb` returns a textured glTF binary instead.
* `POST /complete-texture`: sparse (UV, RGB) samples -> a full 224x224 UV texture.

Conventions: OpenCV camera (x right, y down, z forward, metres); image pixels x right,
y down, pixel centres at +0.5; UV u right, v up. Errors are `{"detail": "..."}`.
"""


def parse_bbox(text: str | None) -> np.ndarray | None:
    """Text "x1,y1,x2,y2" -> (4,) float64, None for absent/empty. Range checks: pipeline."""
    if text is None or not text.strip():
        return None
    parts = [p.strip() for p in text.replace(";", ",").split(",")]
    shown = text if len(text) <= 60 else text[:57] + "..."
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 4:
        raise RequestError(
            422, f"bbox: expected 4 comma-separated numbers x1,y1,x2,y2, got {shown!r}"
        )
    if not all(math.isfinite(v) for v in values):
        raise RequestError(422, f"bbox: numbers must be finite, got {shown!r}")
    if not BBOX_RE.search(text):  # float() also reads 1_0, 1e100, non-ASCII digits
        raise RequestError(
            422, f"bbox: write the numbers as plain decimals (e.g. 120,80.5,360,330), got {shown!r}"
        )
    return np.array(values)


def parse_include(text: str | None) -> set[str]:
    """Comma list "texture,overlay" -> the set; absent (or empty: a form cannot tell the
    two apart) means both, "none" neither."""
    if text is None or not text.strip():
        return set(INCLUDE_CHOICES)
    items = {p.strip().lower() for p in text.split(",") if p.strip()}
    if items == {"none"}:
        return set()
    unknown = sorted(items - set(INCLUDE_CHOICES))
    if unknown:
        raise RequestError(
            422,
            f"include: unknown item(s) {', '.join(map(repr, unknown))}; use a comma "
            f"list of {' and '.join(INCLUDE_CHOICES)}, or none",
        )
    return items


def sample_array(rows: list[list[float]], name: str, width: int) -> np.ndarray:
    """A JSON list of `width`-number samples -> (L, width) float64, or 422 naming the row."""
    for i, row in enumerate(rows):
        if len(row) != width:
            raise RequestError(422, f"{name}[{i}]: expected {width} numbers, got {len(row)}")
    array = np.asarray(rows, np.float64).reshape(len(rows), width)
    bad = ~np.isfinite(array).all(1)
    if bad.any():
        i = int(np.argmax(bad))
        raise RequestError(422, f"{name}[{i}]: NaN or infinity in {rows[i]}; send finite numbers")
    return array


def check_samples(req: CompleteTextureRequest, max_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """The request's (L, 2) uv and (L, 3) rgb in [0, 1], or the 413/422 that says why not."""
    n_uv, n_rgb = len(req.uv), len(req.rgb)
    if n_uv == 0 or n_rgb == 0:
        raise RequestError(422, "uv and rgb are empty; send at least one sample")
    if max(n_uv, n_rgb) > max_samples:
        raise RequestError(
            413,
            f"{max(n_uv, n_rgb)} samples; the limit is {max_samples} "
            f"({env_name('max_samples')}): subsample them",
        )
    if n_uv != n_rgb:
        raise RequestError(422, f"uv has {n_uv} samples but rgb has {n_rgb}; send one rgb per uv")
    uv = sample_array(req.uv, "uv", 2)
    rgb = sample_array(req.rgb, "rgb", 3)
    outside = ((uv < 0) | (uv > 1)).any(1)
    if outside.any():
        i = int(np.argmax(outside))
        raise RequestError(
            422, f"uv[{i}] = {req.uv[i]} is outside [0, 1]; UVs are u right, v up, both in [0, 1]"
        )
    top = 1.0 if req.rgb_range == "0-1" else 255.0
    outside = ((rgb < 0) | (rgb > top)).any(1)
    if outside.any():
        i = int(np.argmax(outside))
        hint = ' (use rgb_range "0-255" for 8-bit colours)' if top == 1.0 else ""
        raise RequestError(
            422,
            f"rgb[{i}] = {req.rgb[i]} is outside [0, {top:g}] for "
            f"rgb_range {req.rgb_range!r}{hint}",
        )
    return uv, rgb / top


class ServiceState:
    """What the routes share: settings, metrics, and the pipeline once models are ready."""

    def __init__(self, settings: Settings, metrics: Metrics):
        self.settings = settings
        self.metrics = metrics
        self.pipeline: Pipeline | None = None
        self.error: str | None = None
        self.ready = threading.Event()
        self.topology = TopologyCache()
        self._thread: threading.Thread | None = None

    def start_loading(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self.load, name="handtex-load", daemon=True)
            self._thread.start()

    def load(self) -> None:
        """Load and warm up the models (runs in a background thread). A failure is kept in
        `error`, which /readyz and the compute routes report."""
        s = self.settings
        try:
            models = load_models(s.model_dir, s.threads, s.frontend_dir)
            ms = models.warm_up()
            pipeline = Pipeline(
                models,
                s.texture_samples,
                s.render_max_side,
                s.overlay_alpha,
                s.concurrency,
                s.keep_observed,
                s.mesh,
            )
            # One whole request's worth of work, so the first user does not pay for lazy
            # imports (trimesh alone takes ~0.3 s) and first-touch allocations.
            # The default path (a given box: landmarks, the keypoint regressor and the fit
            # or the regressor, texture, overlay), and the detector.
            grey = np.full((256, 256, 3), 128, np.uint8)
            pipeline.find_hands(grey, hands="all")
            result = pipeline.reconstruct_hands(grey, "right", np.array([64.0, 64.0, 192.0, 192.0]))
            rec = result.hands[0]
            reconstruction_glb(rec.vertices, rec.faces, rec.uvs, rec.faces_uv, rec.texture)
            png_bytes(result.overlay)
        except ModelError as err:
            self.error = str(err)
            log.error("models not loaded: %s", err)
            return
        except Exception as err:  # noqa: BLE001 - a dead loader thread would hang /readyz
            self.error = f"warm-up failed ({type(err).__name__}: {err}); see the server log"
            log.exception("warm-up failed")
            return
        self.pipeline = pipeline
        self.ready.set()
        self.metrics.ready.set(1)
        log.info("ready: warm-up %s ms", {k: round(v) for k, v in ms.items()})

    def wait_ready(self, timeout: float | None = None) -> bool:
        return self.ready.wait(timeout)

    def require_pipeline(self) -> Pipeline:
        if self.pipeline is None:
            why = self.error or "the models are still loading; retry when GET /readyz is 200"
            raise _NotReady(why)
        return self.pipeline


class _NotReady(RequestError):
    def __init__(self, why: str):
        super().__init__(503, why, headers={"Retry-After": "1"})


def _api_key_dependency(settings: Settings):
    """A dependency that answers 401 unless the request carries the configured API key."""
    header = APIKeyHeader(
        name="X-API-Key", auto_error=False, description="the key set in HANDTEX_API_KEY"
    )
    bearer = HTTPBearer(auto_error=False, description="alternatively: Authorization: Bearer")
    expected = settings.api_key.get_secret_value().encode() if settings.api_key else b""

    # Defaults, not Annotated: the annotations are strings (future import) and could not
    # see these closure variables.
    def require_api_key(
        key: str | None = Depends(header),  # noqa: B008
        auth: HTTPAuthorizationCredentials | None = Depends(bearer),  # noqa: B008
    ) -> None:
        supplied = key or (auth.credentials if auth else None)
        if not supplied:
            raise RequestError(
                401,
                "missing API key: send it in the X-API-Key header (or Authorization: Bearer <key>)",
            )
        if not secrets.compare_digest(supplied.encode(), expected):
            raise RequestError(
                401,
                "wrong API key: check the X-API-Key header against the server's HANDTEX_API_KEY",
            )

    return require_api_key


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service app. Models load in the background when the app starts (its lifespan)."""
    settings = settings or Settings()
    metrics = Metrics()
    state = ServiceState(settings, metrics)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        state.start_loading()
        yield

    app = FastAPI(
        title="HandTex", version=handtex.__version__, description=DESCRIPTION, lifespan=lifespan
    )
    app.state.service = state
    errors.install(app)
    install_limits(app, settings.max_samples)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_bytes)
    app.add_middleware(MetricsMiddleware, metrics=metrics, router=app.router)
    guarded = [Depends(_api_key_dependency(settings))] if settings.api_key else []

    @app.post(
        "/reconstruct",
        response_model=ReconstructResponse | HandsResponse,
        dependencies=guarded,
        summary="Photo -> 3D hand meshes, cameras, MANO parameters, textures and overlay",
        responses=RECONSTRUCT_RESPONSES,
    )
    def reconstruct(
        image: ImageFile,
        bbox: BboxForm = None,
        side: SideForm = "auto",
        hands: HandsForm = "one",
        include: IncludeForm = None,
        output_format: FormatForm = "json",
    ) -> Response:
        """Reconstruct the hands in `image` (module docstring of service.pipeline)."""
        timer = StageTimer()
        pipeline = state.require_pipeline()
        box = parse_bbox(bbox)
        wanted = parse_include(include)
        if output_format == "glb":
            wanted = {"texture"}  # a GLB is always textured; no overlay in it
        with timer.stage("decode"):
            data = image.file.read(settings.max_bytes + 1)
            if len(data) > settings.max_bytes:
                raise RequestError(413, too_large_message(None, settings.max_bytes, "image"))
            photo = decode_image(data, settings.max_pixels)
        textures: list[PendingPNG | None] = []
        overlay = OverlayPNG((photo.shape[1], photo.shape[0]))

        def encode_textures(recs: list) -> None:  # deflating while the overlay is drawn
            textures[:] = png_start([r.texture if "texture" in wanted else None for r in recs])

        json_out = output_format == "json"
        with pipeline.slot(timer):
            result = pipeline.reconstruct_hands(
                photo,
                side,
                box,
                hands,
                texture="texture" in wanted,
                overlay="overlay" in wanted,
                timer=timer,
                on_found=overlay.found if json_out and "overlay" in wanted else None,
                on_view=overlay.placed if json_out and "overlay" in wanted else None,
                on_textures=encode_textures if json_out else None,
            )
        if output_format == "glb" and not result.hands:
            raise RequestError(
                422,
                "no hand found in the photo, so there is no mesh for a "
                "GLB; send a photo with a visible hand or give its "
                "bbox",
            )
        # The encode stage ends once the JSON is written (its `timings_ms`, the body's last
        # key, is read then), so the timings the response reports include its own encoding.
        encode_start = time.perf_counter()
        taken: dict[str, float] = {}

        def timings() -> dict[str, float]:
            if not taken:
                timer.add("encode", 1000.0 * (time.perf_counter() - encode_start))
                taken.update(timer.total())
            return taken

        if output_format == "glb":
            body = hands_glb(
                [
                    (
                        f"hand_{i}_{rec.side}",
                        (rec.vertices, rec.faces, rec.uvs, rec.faces_uv, rec.texture),
                    )
                    for i, rec in enumerate(result.hands)
                ]
            )
        else:
            over = overlay.pending(result)
            if hands == "all":
                body = hands_json(result, state.topology, textures, over, timings)
            else:
                body = reconstruction_json(
                    result.hands[0], state.topology, textures[0], over, timings
                )
        metrics.observe_stages(timings())
        for rec in result.hands:
            if rec.texture is not None:
                metrics.samples.observe(rec.samples)
        headers = {"Server-Timing": server_timing(timings())}
        if output_format == "glb":
            name = "hands.glb" if hands == "all" else "hand.glb"
            headers["Content-Disposition"] = f'attachment; filename="{name}"'
            return Response(body, media_type=GLB_MEDIA_TYPE, headers=headers)
        return Response(body, media_type="application/json", headers=headers)

    @app.post(
        "/complete-texture",
        dependencies=guarded,
        summary="Sparse UV-RGB samples -> full UV texture (PNG, or JSON with base64)",
        responses=COMPLETE_TEXTURE_RESPONSES,
    )
    def complete_texture(req: CompleteTextureRequest) -> Response:
        """Complete a texture from samples (uv in [0, 1]^2, v up; rgb in `rgb_range`)."""
        timer = StageTimer()
        pipeline = state.require_pipeline()
        with timer.stage("validate"):
            uv, rgb = check_samples(req, settings.max_samples)
        with pipeline.slot(timer), timer.stage("completer"):
            texture = pipeline.complete(uv, rgb)
        with timer.stage("encode"):
            png = png_bytes(texture)
        timings = timer.total()
        metrics.observe_stages(timings)
        headers = {"Server-Timing": server_timing(timings)}
        if req.format == "png":
            return Response(png, media_type="image/png", headers=headers)
        body = {
            "texture_png": b64(png),
            "size": int(texture.shape[0]),
            "samples": len(uv),
            "timings_ms": timings,
        }
        return JSONResponse(body, headers=headers)

    @app.get("/healthz", response_model=Health, summary="Liveness: the process answers")
    def healthz() -> dict:
        return {"status": "ok"}

    @app.get(
        "/readyz",
        response_model=Health,
        responses=READYZ_RESPONSES,
        summary="Readiness: models loaded and warmed up",
    )
    def readyz() -> Response:
        if state.ready.is_set():
            return JSONResponse({"status": "ready"})
        detail = state.error or "the models are loading"
        return JSONResponse({"detail": detail}, status_code=503, headers={"Retry-After": "1"})

    @app.get("/v1/info", summary="Service version, limits and model metadata")
    def info() -> dict:
        pipeline = state.pipeline
        return {
            "service": "handtex",
            "version": handtex.__version__,
            "ready": state.ready.is_set(),
            "error": state.error,
            "limits": settings.limits(),
            "api_key_required": settings.api_key is not None,
            "texture_samples": settings.texture_samples,
            "keep_observed": settings.keep_observed,
            "mesh": settings.mesh,
            "render_max_side": settings.render_max_side,
            "concurrency": settings.concurrency,
            "models": pipeline.models.describe() if pipeline else None,
        }

    @app.get(
        "/metrics",
        summary="Prometheus metrics",
        response_class=Response,
        responses={200: {"content": {"text/plain": {}}}},
    )
    def prometheus() -> Response:
        return Response(metrics.exposition(), media_type=metrics.content_type)

    from service.demo import router as demo_router

    app.include_router(demo_router)
    return app
