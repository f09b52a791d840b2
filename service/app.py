"""The HTTP door: `create_app(settings)` builds the FastAPI app (ARCHITECTURE.md section 7).

Routes only parse and check input, call the inference core (`handtex.runtime`; /reconstruct's
sequence of its steps and encodings is `service.reconstruct`) and answer; every refusal is a
4xx `{"detail": "..."}` that says what to fix (`service.errors`). What routes depend on, the
loaded pipeline with its readiness and the API key, is `service.deps`. Compute routes are
plain `def`s: FastAPI runs them in its thread pool, the pipeline admits
`HANDTEX_CONCURRENCY` at a time, and onnxruntime sessions are shared (thread-safe).
"""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

import numpy as np
from fastapi import Depends, FastAPI, UploadFile
from fastapi.responses import JSONResponse, Response

import handtex
from handtex.runtime.encode import (
    b64,
    png_bytes,
    server_timing,
)
from handtex.runtime.errors import TooLarge
from handtex.runtime.images import decode_image, too_large_message
from handtex.runtime.pipeline import HandsResult, StageTimer
from handtex.runtime.settings import env_name
from service import errors
from service.config import Settings
from service.deps import ServiceState, api_key_dependency
from service.errors import RequestError
from service.limits import BodyLimitMiddleware
from service.metrics import Metrics, MetricsMiddleware
from service.reconstruct import (
    EncodeTimer,
    glb_body,
    json_body,
    reconstruct_encoding,
)
from service.schemas import (
    BBOX_RE,
    COMPLETE_TEXTURE_RESPONSES,
    DEFAULT_INCLUDE,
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
    """Text "x1,y1,x2,y2" -> (4,) float64, None for absent/empty; the box's checks are the
    core's (`handtex.runtime.pipeline.check_bbox`)."""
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
    box = np.array(values)
    # float() also reads 1_0, 1e100 and non-ASCII digits, which the documented pattern refuses;
    # a non-finite box is the core's to refuse (check_bbox), with its own message
    if np.isfinite(box).all() and not BBOX_RE.search(text):
        raise RequestError(
            422, f"bbox: write the numbers as plain decimals (e.g. 120,80.5,360,330), got {shown!r}"
        )
    return box


def parse_include(text: str | None) -> set[str]:
    """Comma list "texture,overlay" -> the set; absent (or empty: a form cannot tell the
    two apart) means `DEFAULT_INCLUDE`, "none" nothing."""
    if text is None or not text.strip():
        return set(DEFAULT_INCLUDE)
    items = {p.strip().lower() for p in text.split(",") if p.strip()}
    if items == {"none"}:
        return set()
    unknown = sorted(items - set(INCLUDE_CHOICES))
    if unknown:
        raise RequestError(
            422,
            f"include: unknown item(s) {', '.join(map(repr, unknown))}; use a comma "
            f"list of {', '.join(INCLUDE_CHOICES)}, or none",
        )
    return items


def read_upload(image: UploadFile, settings: Settings) -> np.ndarray:
    """The uploaded photo decoded (`decode_image`), refused when over `max_bytes` or
    `max_pixels`."""
    data = image.file.read(settings.max_bytes + 1)
    if len(data) > settings.max_bytes:
        raise TooLarge(too_large_message(None, settings.max_bytes, "image"))
    return decode_image(data, settings.max_pixels)


def observe(metrics: Metrics, result: HandsResult, timings: dict[str, float]) -> None:
    """Count one /reconstruct answer in the metrics: its stages and each hand's samples."""
    metrics.observe_stages(timings)
    for rec in result.hands:
        if rec.texture is not None:
            metrics.samples.observe(rec.texture_samples)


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
    guarded = [Depends(api_key_dependency(settings))] if settings.api_key else []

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
        """Reconstruct the hands in `image` (docs/pipeline.md)."""
        timer = StageTimer()
        pipeline = state.require_pipeline()
        box = parse_bbox(bbox)
        wanted = parse_include(include) if output_format == "json" else {"texture"}
        with timer.stage("decode"):
            photo = read_upload(image, settings)
        with pipeline.slot(timer):
            encoded = reconstruct_encoding(
                pipeline, photo, side, box, hands, wanted, output_format == "json", timer
            )
        timings = EncodeTimer(timer)
        if output_format == "glb":
            body = glb_body(encoded.result)
        else:
            body = json_body(encoded, hands, state.topology, timings)
        observe(metrics, encoded.result, timings())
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
