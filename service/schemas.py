"""Request and response models: the OpenAPI page (/docs, /openapi.json) is generated from these.

Field names are the API contract (ARCHITECTURE.md section 7) and the demo page codes
against them; add fields, never rename. Geometry is in the OpenCV camera frame (x right,
y down, z forward), metres; 2D is image pixels (x right, y down, pixel centres at +0.5);
UV is u right, v up; textures are PNG with row 0 at v = 1.

The request schemas say what the routes' validation enforces, rule for rule, so that a
client generated from /openapi.json or a fuzzer reading it sends what the service accepts:
item sizes, ranges, enums, the `bbox` and `include` grammars as patterns, and the sample
limit of the running server (`install_limits`). The checks themselves stay in the routes
(`service.app`), whose messages name the offending row and the fix; the constraints here are
declared with `WithJsonSchema`/`json_schema_extra` so that pydantic does not answer first
with a generic message. Rules between fields (as many rgb as uv, a box inside the photo)
cannot be written in JSON Schema: each field's description states them.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from fastapi import FastAPI, File, Form, UploadFile
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, WithJsonSchema

from handtex.runtime.images import ACCEPTED_TEXT
from handtex.runtime.pipeline import BBOX_MAX_SCALE
from handtex.skeleton import NUM_BETAS, NUM_JOINTS, NUM_KEYPOINTS

GLB_MEDIA_TYPE = "model/gltf-binary"
INCLUDE_CHOICES = ("texture", "overlay", "albedo")
DEFAULT_INCLUDE = ("texture", "overlay")  # include absent or empty

# -- /reconstruct's form fields ---------------------------------------------------------------

# A bbox number: plain decimal notation, at most 15 integer digits and a 2-digit exponent, so
# that every number the pattern admits is finite as a float (1e999 or 400 digits would not be).
_BBOX_NUMBER = r"[+-]?(?:[0-9]{1,15}(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,2})?"
# Empty (or blank: a form field left empty) means no box; else 4 numbers, "," or ";" between.
BBOX_PATTERN = rf"^\s*(?:(?:{_BBOX_NUMBER}\s*[,;]\s*){{3}}{_BBOX_NUMBER}\s*)?$"
BBOX_RE = re.compile(BBOX_PATTERN)


def _any_case(word: str) -> str:
    # JSON Schema patterns (ECMA-262) have no case-insensitive flag.
    return "".join(f"[{c}{c.upper()}]" for c in word)


def _comma_list(item: str) -> str:
    return rf"\s*(?:{item})?\s*(?:,\s*(?:{item})?\s*)*"


# What `service.app.parse_include` accepts: a comma list of texture/overlay/albedo, or of none, any
# case, blanks around items and empty items ignored.
INCLUDE_PATTERN = (
    rf"^(?:{_comma_list('|'.join(map(_any_case, INCLUDE_CHOICES)))}"
    rf"|{_comma_list(_any_case('none'))})$"
)

ImageFile = Annotated[
    UploadFile,
    File(
        description=f"the photo: {ACCEPTED_TEXT} (the format is read from its bytes), at "
        "most HANDTEX_MAX_BYTES bytes and HANDTEX_MAX_PIXELS pixels (GET /v1/info: limits)"
    ),
]
BboxForm = Annotated[
    str | None,
    Form(
        description="the hand's box 'x1,y1,x2,y2' in image pixels (x right, y down), plain "
        "decimal numbers; empty or absent: the hand detector finds the hands. Checked against "
        "the photo too: x2 >= x1 + 1 and y2 >= y1 + 1, the box overlaps the photo, and it is "
        f"at most {BBOX_MAX_SCALE:g} times the photo's longer side (else 422)",
        examples=["338,166.5,465,245.8"],
    ),
    WithJsonSchema({"type": "string", "pattern": BBOX_PATTERN}),
]
SideForm = Annotated[
    Literal["auto", "right", "left"],
    Form(
        description="which hand: auto (the landmark network's handedness), or right/left for "
        "every hand; empty means the default"
    ),
]
HandsForm = Annotated[
    Literal["one", "all"],
    Form(
        description="one: the hand in bbox, or the detected hand of highest presence (422 if "
        "the photo shows none); all: every detected hand, answered as "
        "{image_size, hands: [...], overlay_png, timings_ms}; empty means the default"
    ),
]
IncludeForm = Annotated[
    str | None,
    Form(
        description="comma list of what to include: texture, overlay, albedo (the texture "
        "with the photo's fitted lighting divided out; any case and order); 'none' skips the "
        "texture completion; empty or absent: texture,overlay",
        examples=["texture,overlay", "texture,albedo", "none"],
    ),
    WithJsonSchema({"type": "string", "pattern": INCLUDE_PATTERN}),
]
FormatForm = Annotated[
    Literal["json", "glb"],
    Form(
        alias="format",
        description="json, or glb: a textured glTF binary (always textured, no overlay); empty "
        "means the default",
    ),
]

# -- /complete-texture's body -----------------------------------------------------------------

# The numbers are strict (a JSON number, not "0.5" or true) so that the body the schema calls
# invalid is refused; sizes and ranges are checked by `service.app.check_samples`.
_Number = StrictFloat
_SAMPLES_TEXT = (
    "at least 1 and at most HANDTEX_MAX_SAMPLES (this server's limit is the maxItems, and "
    "GET /v1/info: limits.max_samples; more is a 413)"
)


class CompleteTextureRequest(BaseModel):
    """Sparse UV-RGB samples to complete into a full texture. `uv` and `rgb` have the same
    length (one rgb per uv), which JSON Schema cannot say; the rgb range depends on
    `rgb_range` (the `if`/`then` below)."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"uv": [[0.5, 0.5], [0.25, 0.75]], "rgb": [[0.8, 0.6, 0.5], [0.7, 0.5, 0.4]]}
            ],
            # rgb_range "0-1" (or absent: its default) caps each rgb value at 1.
            "if": {"properties": {"rgb_range": {"const": "0-1"}}},
            "then": {"properties": {"rgb": {"items": {"items": {"maximum": 1}}}}},
        }
    )

    uv: list[list[_Number]] = Field(
        description=f"(L, 2) [u, v] pairs, each in [0, 1], u right, v up; {_SAMPLES_TEXT}",
        json_schema_extra={
            "minItems": 1,
            "items": {
                "type": "array",
                "minItems": 2,
                "maxItems": 2,
                "items": {"type": "number", "minimum": 0, "maximum": 1},
            },
        },
    )
    rgb: list[list[_Number]] = Field(
        description="(L, 3) [r, g, b] triples, one per uv (as many as uv: 422 otherwise), each "
        "value in [0, 1] for rgb_range '0-1' (the default) or in [0, 255] for '0-255'",
        json_schema_extra={
            "minItems": 1,
            "items": {
                "type": "array",
                "minItems": 3,
                "maxItems": 3,
                "items": {"type": "number", "minimum": 0, "maximum": 255},
            },
        },
    )
    rgb_range: Literal["0-1", "0-255"] = Field("0-1", description="scale of the rgb values")
    format: Literal["png", "json"] = Field(
        "png", description="png: image/png body; json: {texture_png (base64), size, timings_ms}"
    )


def install_limits(app: FastAPI, max_samples: int) -> None:
    """Make `app`'s OpenAPI document state this server's sample limit (`maxItems` of
    /complete-texture's uv and rgb), which is a setting and so not known to the model."""
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = generate()
            fields = schema["components"]["schemas"]["CompleteTextureRequest"]["properties"]
            for name in ("uv", "rgb"):
                fields[name]["maxItems"] = max_samples
        return app.openapi_schema

    app.openapi = openapi  # FastAPI's documented way to amend the generated document


# -- responses --------------------------------------------------------------------------------

Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Face = Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=3, max_length=3)]
Probability = Annotated[float, Field(ge=0, le=1)]
Timings = Annotated[
    dict[str, Annotated[float, Field(ge=0)]],
    Field(description="milliseconds per pipeline stage, and `total` (server side)"),
]
ImageSize = Annotated[
    list[Annotated[int, Field(ge=1)]],
    Field(min_length=2, max_length=2, description="[W, H] of the photo after EXIF rotation"),
]


class Camera(BaseModel):
    """The full-image pinhole camera the mesh is placed in (HaMeR's demo camera)."""

    focal_length: Vec2 = Field(description="[fx, fy] pixels", examples=[[25000, 25000]])
    principal_point: Vec2 = Field(description="[cx, cy] pixels: the image centre")
    translation: Vec3 = Field(
        description="[tx, ty, tz] metres, added to the hand model's frame to place it in the "
        "camera (already included in `vertices` and `joints_3d`)"
    )


class Mano(BaseModel):
    """MANO-compatible parameters (axis-angle, MANO's joint order)."""

    global_orient: list[float] = Field(
        min_length=3, max_length=3, description="(3,) axis-angle of the wrist"
    )
    hand_pose: list[float] = Field(
        min_length=3 * (NUM_JOINTS - 1),
        max_length=3 * (NUM_JOINTS - 1),
        description="(45,) 15 finger joints x axis-angle, MANO order (index, middle, pinky, "
        "ring, thumb; 3 joints each)",
    )
    betas: list[float] = Field(
        min_length=NUM_BETAS,
        max_length=NUM_BETAS,
        description="(10,) shape coefficients of the hand asset",
    )


class LightingReport(BaseModel):
    """The photo's lighting as fitted to the hand's seen texels (handtex.lighting): grey
    shading s(n) = clamp(sum_k coefficients[k] Y_k(n), clamp[0], clamp[1]) of the mesh's unit
    normal n in the camera frame (x right, y down, z forward), Y the real spherical
    harmonics of order <= 2 in the order 1; y, z, x; xy, yz, 3z^2 - 1, xz, x^2 - y^2, with
    their usual constants. texture = albedo x s(n); the median s over the seen texels is 1."""

    model: Literal["sh2_grey"] = Field(description="the lighting model")
    coefficients: list[float] = Field(min_length=9, max_length=9, description="(9,) SH weights")
    clamp: list[float] = Field(
        min_length=2, max_length=2, description="[lo, hi]: the shading range seen"
    )
    samples: int = Field(ge=0, description="samples fitted to (0: no fit, shading 1)")


class FitReport(BaseModel):
    """The Levenberg-Marquardt fit of the hand to the landmark keypoints (handtex.fit)."""

    residual_px_before: float = Field(
        ge=0,
        description="mean 2D distance, mesh keypoints to landmarks, at the initialisation (pixels)",
    )
    residual_px_after: float = Field(ge=0, description="the same after the fit (pixels)")
    iterations: int = Field(ge=0, description="LM iterations run")


Keypoints2D = Annotated[list[Vec2], Field(min_length=NUM_KEYPOINTS, max_length=NUM_KEYPOINTS)]


class ReconstructResponse(BaseModel):
    """One hand reconstructed from one photo (`hands=one`; also each of `hands=all`'s)."""

    side: Literal["right", "left"] = Field(
        description="the hand reconstructed: the caller's `side`, or with side=auto the "
        "landmark network's handedness"
    )
    image_size: ImageSize
    bbox: list[float] = Field(
        min_length=4,
        max_length=4,
        description="[x1, y1, x2, y2] hand box used; HaMeR's crop is 2x its longer side",
    )
    vertices: list[Vec3] = Field(description="(V, 3) mesh vertices, camera frame, metres")
    faces: list[Face] = Field(description="(F, 3) vertex ids, CCW seen from outside")
    uv: list[Vec2] = Field(description="(Vt, 2) UV points, u right, v up")
    faces_uv: list[Face] = Field(description="(F, 3) ids into `uv`, per face corner")
    joints_3d: list[Vec3] = Field(
        min_length=NUM_KEYPOINTS,
        max_length=NUM_KEYPOINTS,
        description="(21, 3) OpenPose-order joints, camera frame",
    )
    keypoints_2d: Keypoints2D = Field(
        description="(21, 2) joints_3d projected through `camera`, image pixels"
    )
    landmarks_2d: Keypoints2D | None = Field(
        description="(21, 2) the landmark network's keypoints (MediaPipe hand_landmark_full), "
        "OpenPose order, image pixels; null if the front end did not run"
    )
    presence: Probability | None = Field(
        description="the landmark network's probability that its crop holds a hand"
    )
    handedness_score: Probability | None = Field(
        description="the landmark network's probability that this is the returned `side` "
        "(low when a given side disagrees with it)"
    )
    detection_score: Probability | None = Field(
        description="the palm detector's score; null when the hand's box was given"
    )
    fit: FitReport | None = Field(
        description="how well the mesh meets the landmark keypoints, before and after the "
        "fit; null when the mesh came from the regressor alone (HANDTEX_MESH=regressor)"
    )
    camera: Camera
    mano: Mano
    texture_samples: int = Field(ge=0, description="visible pixels the texture was completed from")
    lighting: LightingReport | None = Field(
        description="the lighting fitted to the seen skin and divided out before completing; "
        "null when no texture was computed"
    )
    texture_png: str | None = Field(
        description="base64 PNG, the completed UV texture (224x224, row 0 at v = 1), lit as "
        "the photo is; null when not included"
    )
    albedo_png: str | None = Field(
        description="base64 PNG, the same texture with `lighting` divided out (the skin under "
        "its median light); null unless include has albedo"
    )
    overlay_png: str | None = Field(
        description="base64 PNG, the textured mesh blended over the photo (downscaled to "
        "HANDTEX_RENDER_MAX_SIDE); null when not included, and in each hand of hands=all"
    )
    timings_ms: Timings


class HandsResponse(BaseModel):
    """Every hand found in one photo (`hands=all`), by decreasing `presence` (the landmark
    network's confidence that it is a hand)."""

    image_size: ImageSize
    hands: list[ReconstructResponse] = Field(
        description="one object per hand (their overlay_png is null: the overlay is shared); "
        "empty when the photo has no hand"
    )
    overlay_png: str | None = Field(
        description="base64 PNG, every hand's textured mesh over the photo; null when not included"
    )
    timings_ms: Timings = Field(
        description="milliseconds per stage summed over hands, and `total` (server side)"
    )


class TextureResponse(BaseModel):
    """/complete-texture with format=json."""

    texture_png: str = Field(description="base64 PNG, (size, size) RGB, row 0 at v = 1")
    size: int = Field(ge=1, description="texture side in texels")
    samples: int = Field(ge=1, description="samples used")
    timings_ms: Timings


class Health(BaseModel):
    status: Literal["ok", "ready"] = Field(description="/healthz: ok; /readyz: ready")


class Problem(BaseModel):
    """Every error: one sentence that says what to fix, and nothing else."""

    model_config = ConfigDict(extra="forbid")

    detail: str


# -- what each route answers, with real error bodies as examples ------------------------------

# Messages as the service writes them (tests/test_service_schemas.py sends the request behind
# each and compares).
ERROR_EXAMPLES: dict[str, dict[int, dict[str, str]]] = {
    "/reconstruct": {
        400: {
            "no multipart boundary": "could not parse the request body (Missing boundary in "
            "multipart; content type multipart/form-data): send multipart/form-data with the "
            "photo as file field 'image' (curl -F image=@hand.jpg)",
        },
        401: {
            "no key": "missing API key: send it in the X-API-Key header (or Authorization: "
            "Bearer <key>)",
        },
        413: {
            "too many pixels": "the image is 10000x6000 (60.0 MP); the limit is 50.0 MP "
            "(HANDTEX_MAX_PIXELS): downscale it or crop the hand",
        },
        415: {
            "a GIF": "GIF images are not supported; send a JPEG, PNG or WebP file",
        },
        422: {
            "box outside the photo": "bbox 120,80,360,330 lies outside the 1x1 image; give "
            "the hand's box in the image's pixels (x right, y down)",
            "no hand": "no hand found in the 640x480 photo; send a photo where a hand is "
            "visible, or give its box in bbox (x1,y1,x2,y2)",
            "unknown side": "side: Input should be 'auto', 'right' or 'left', got 'middle'",
            "no image": "image: required; send the photo as the multipart/form-data file "
            "field 'image'",
        },
        503: {
            "loading": "the models are still loading; retry when GET /readyz is 200",
        },
    },
    "/complete-texture": {
        400: {
            "bad Content-Length": "Content-Length header is not a number",
        },
        401: {
            "no key": "missing API key: send it in the X-API-Key header (or Authorization: "
            "Bearer <key>)",
        },
        413: {
            "too many samples": "100001 samples; the limit is 100000 (HANDTEX_MAX_SAMPLES): "
            "subsample them",
        },
        422: {
            "lengths differ": "uv has 2 samples but rgb has 1; send one rgb per uv",
            "uv outside [0, 1]": "uv[0] = [0.5, 1.5] is outside [0, 1]; UVs are u right, v "
            "up, both in [0, 1]",
            "8-bit colours": "rgb[0] = [1.0, 2.0, 1.0] is outside [0, 1] for rgb_range '0-1' "
            '(use rgb_range "0-255" for 8-bit colours)',
        },
        503: {
            "loading": "the models are still loading; retry when GET /readyz is 200",
        },
    },
    "/readyz": {
        503: {"loading": "the models are loading"},
    },
}
_ERROR_TEXT = {
    400: "the body cannot be parsed",
    401: "API key missing or wrong (only when the server has HANDTEX_API_KEY set)",
    413: "too large: body over HANDTEX_MAX_BYTES, photo over HANDTEX_MAX_PIXELS, or samples "
    "over HANDTEX_MAX_SAMPLES",
    415: "not a JPEG, PNG or WebP photo, or a corrupt one",
    422: "malformed or inconsistent input",
    503: "the models are not ready yet (or failed to load: the message says why)",
}
_RETRY_AFTER = {
    "Retry-After": {
        "description": "seconds to wait before retrying",
        "required": True,
        "schema": {"type": "integer", "minimum": 0},
    }
}
_SERVER_TIMING = {
    "Server-Timing": {
        "description": "milliseconds per pipeline stage (shown by browsers' devtools)",
        "required": True,
        "schema": {"type": "string"},
    }
}


def error_responses(path: str) -> dict[int | str, dict[str, Any]]:
    """The 4xx/5xx entries of a route's `responses=`: `Problem` bodies with examples."""
    out: dict[int | str, dict[str, Any]] = {}
    for status, examples in ERROR_EXAMPLES[path].items():
        entry: dict[str, Any] = {
            "model": Problem,
            "description": _ERROR_TEXT[status],
            "content": {
                "application/json": {
                    "examples": {
                        name: {"value": {"detail": detail}} for name, detail in examples.items()
                    }
                }
            },
        }
        if status == 503:
            entry["headers"] = _RETRY_AFTER
        out[status] = entry
    return out


RECONSTRUCT_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {GLB_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}}},
        "description": "JSON (one hand's object for hands=one, {image_size, hands, "
        "overlay_png, timings_ms} for hands=all), or with format=glb a textured glTF binary "
        "with one mesh per hand",
        "headers": _SERVER_TIMING,
    },
    **error_responses("/reconstruct"),
}
COMPLETE_TEXTURE_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {
            "image/png": {"schema": {"type": "string", "format": "binary"}},
            "application/json": {
                "schema": TextureResponse.model_json_schema(
                    ref_template="#/components/schemas/{model}"
                )
            },
        },
        "description": "the texture, row 0 at v = 1",
        "headers": _SERVER_TIMING,
    },
    **error_responses("/complete-texture"),
}
READYZ_RESPONSES: dict[int | str, dict[str, Any]] = error_responses("/readyz")
