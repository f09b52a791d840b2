"""Request and response models: the OpenAPI page (/docs) is generated from these.

Field names are the API contract (ARCHITECTURE.md section 7) and the demo page codes
against them; add fields, never rename. Geometry is in the OpenCV camera frame (x right,
y down, z forward), metres; 2D is image pixels (x right, y down, pixel centres at +0.5);
UV is u right, v up; textures are PNG with row 0 at v = 1.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Vec2 = list[float]
Vec3 = list[float]


class Camera(BaseModel):
    """The full-image pinhole camera the mesh is placed in (HaMeR's demo camera)."""

    focal_length: list[float] = Field(description="[fx, fy] pixels", examples=[[25000, 25000]])
    principal_point: list[float] = Field(description="[cx, cy] pixels: the image centre")
    translation: list[float] = Field(
        description="[tx, ty, tz] metres, added to the hand model's frame to place it in the "
        "camera (already included in `vertices` and `joints_3d`)"
    )


class Mano(BaseModel):
    """MANO-compatible parameters (axis-angle, MANO's joint order)."""

    global_orient: list[float] = Field(description="(3,) axis-angle of the wrist")
    hand_pose: list[float] = Field(
        description="(45,) 15 finger joints x axis-angle, MANO order (index, middle, pinky, "
        "ring, thumb; 3 joints each)"
    )
    betas: list[float] = Field(description="(10,) shape coefficients of the hand asset")


class FitReport(BaseModel):
    """The Levenberg-Marquardt fit of the hand to the landmark keypoints (handtex.fit)."""

    residual_px_before: float = Field(
        description="mean 2D distance, mesh keypoints to landmarks, at the initialisation (pixels)"
    )
    residual_px_after: float = Field(description="the same after the fit (pixels)")
    iterations: int = Field(description="LM iterations run")


class ReconstructResponse(BaseModel):
    """One hand reconstructed from one photo (`hands=one`; also each of `hands=all`'s)."""

    side: Literal["right", "left"] = Field(
        description="the hand reconstructed: the caller's `side`, or with side=auto the "
        "landmark network's handedness"
    )
    image_size: list[int] = Field(description="[W, H] of the photo after EXIF rotation")
    bbox: list[float] = Field(
        description="[x1, y1, x2, y2] hand box used; HaMeR's crop is 2x its longer side"
    )
    vertices: list[Vec3] = Field(description="(V, 3) mesh vertices, camera frame, metres")
    faces: list[list[int]] = Field(description="(F, 3) vertex ids, CCW seen from outside")
    uv: list[Vec2] = Field(description="(Vt, 2) UV points, u right, v up")
    faces_uv: list[list[int]] = Field(description="(F, 3) ids into `uv`, per face corner")
    joints_3d: list[Vec3] = Field(description="(21, 3) OpenPose-order joints, camera frame")
    keypoints_2d: list[Vec2] = Field(
        description="(21, 2) joints_3d projected through `camera`, image pixels"
    )
    landmarks_2d: list[Vec2] | None = Field(
        description="(21, 2) the landmark network's keypoints (MediaPipe hand_landmark_full), "
        "OpenPose order, image pixels; null if the front end did not run"
    )
    presence: float | None = Field(
        description="the landmark network's probability that its crop holds a hand"
    )
    handedness_score: float | None = Field(
        description="the landmark network's probability that this is the returned `side` "
        "(low when a given side disagrees with it)"
    )
    detection_score: float | None = Field(
        description="the palm detector's score; null when the hand's box was given"
    )
    fit: FitReport | None = Field(
        description="how well the mesh meets the landmark keypoints, before and after the "
        "fit; null when the mesh came from the regressor alone (HANDTEX_MESH=regressor)"
    )
    camera: Camera
    mano: Mano
    texture_samples: int = Field(description="visible pixels the texture was completed from")
    texture_png: str | None = Field(
        description="base64 PNG, the completed UV texture (224x224, row 0 at v = 1); null "
        "when not included"
    )
    overlay_png: str | None = Field(
        description="base64 PNG, the textured mesh blended over the photo (downscaled to "
        "HANDTEX_RENDER_MAX_SIDE); null when not included"
    )
    timings_ms: dict[str, float] = Field(
        description="milliseconds per pipeline stage, and `total` (server side)"
    )


class HandsResponse(BaseModel):
    """Every hand found in one photo (`hands=all`), by decreasing `presence` (the landmark
    network's confidence that it is a hand)."""

    image_size: list[int] = Field(description="[W, H] of the photo after EXIF rotation")
    hands: list[ReconstructResponse] = Field(
        description="one object per hand (their overlay_png is null: the overlay is shared); "
        "empty when the photo has no hand"
    )
    overlay_png: str | None = Field(
        description="base64 PNG, every hand's textured mesh over the photo; null when not included"
    )
    timings_ms: dict[str, float] = Field(
        description="milliseconds per stage summed over hands, and `total` (server side)"
    )


class CompleteTextureRequest(BaseModel):
    """Sparse UV-RGB samples to complete into a full texture."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"uv": [[0.5, 0.5], [0.25, 0.75]], "rgb": [[0.8, 0.6, 0.5], [0.7, 0.5, 0.4]]}
            ]
        }
    )

    uv: list[list[float]] = Field(description="(L, 2) [u, v] in [0, 1], u right, v up")
    rgb: list[list[float]] = Field(description="(L, 3) [r, g, b], one per uv, in `rgb_range`")
    rgb_range: Literal["0-1", "0-255"] = Field("0-1", description="scale of the rgb values")
    format: Literal["png", "json"] = Field(
        "png", description="png: image/png body; json: {texture_png (base64), size, timings_ms}"
    )


class TextureResponse(BaseModel):
    """/complete-texture with format=json."""

    texture_png: str = Field(description="base64 PNG, (size, size) RGB, row 0 at v = 1")
    size: int = Field(description="texture side in texels")
    samples: int = Field(description="samples used")
    timings_ms: dict[str, float]


class Health(BaseModel):
    status: str


class Problem(BaseModel):
    """Every error: one sentence that says what to fix."""

    detail: str
