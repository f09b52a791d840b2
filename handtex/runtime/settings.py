"""What the inference core computes and with which models, read once from the environment
(prefix `HANDTEX_`) by pydantic-settings: the settings both doors share.

`RuntimeSettings` holds the model folders, onnxruntime threads, the input limits (bytes and
pixels of a photo) and the pipeline's choices (mesh, texture samples, render size, overlay);
`load_pipeline(settings)` opens the models and builds the `Pipeline` from them. The HTTP door
adds its own fields (host, port, API key, ...) in `service.config.Settings`; the batch door
reads these as they are. `HANDTEX_MODEL_DIR` defaults to the checkout's `models/` when the
code runs from a source tree, else `./models`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from handtex.frontend.pipeline import FrontEndSettings
from handtex.runtime.models import load_models
from handtex.runtime.pipeline import TEXTURE_SAMPLES, Pipeline

ENV_PREFIX = "HANDTEX_"
_CHECKOUT = Path(__file__).resolve().parents[2]


def default_model_dir() -> Path:
    """`models/` of the source checkout this package runs from, else `./models`."""
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "models").is_dir():
        return _CHECKOUT / "models"
    return Path("models")


def env_name(field: str) -> str:
    """The environment variable that sets `field` (for messages)."""
    return f"{ENV_PREFIX}{field.upper()}"


class RuntimeSettings(BaseSettings):
    """The core's settings; each field is `HANDTEX_<NAME>` in the environment."""

    # An empty variable (compose's `${HANDTEX_API_KEY:-}`) counts as unset, not as "".
    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="ignore", env_ignore_empty=True)

    model_dir: Path = Field(
        default_factory=default_model_dir,
        description="folder with regressor.onnx and texture_completer.onnx",
    )
    frontend_dir: Path | None = Field(
        None,
        description="folder with MediaPipe's palm_detection_full.onnx and hand_landmark_full.onnx "
        "(default: model_dir/mediapipe if it has them, else the committed models/mediapipe)",
    )
    threads: int | None = Field(
        None, ge=1, description="onnxruntime intra-op threads per model (default: all cores)"
    )
    ort_cache_dir: Path | None = Field(
        None,
        description="folder where onnxruntime's optimised graph of each model is saved on the "
        "first start and read on later ones (a quicker start; keyed by model, onnxruntime "
        "and CPU); unset: every start optimises the graphs again",
    )
    split_crops: bool = Field(
        False,
        description="the landmark network runs a call of several crops (the given box's four "
        "rotations, the second pass's plain and mirrored crop) as two halves at once on two "
        "one-thread sessions instead of one batched call on `threads` threads",
    )
    spinning: Literal["never", "alone"] = Field(
        "alone",
        description="alone: while one request computes, onnxruntime's pool threads spin "
        "within each network's run instead of sleeping between its parallel sections (5-7% "
        "faster alone, at 50-65 MB more memory: a second session per network, the image "
        "regressor's only with mesh=regressor, 35-50 MB more); under concurrent requests "
        "the sessions that never spin run (spinning threads would take the other "
        "request's cores); never: no spinning "
        "sessions (bench/results/issue25.md)",
    )
    concurrency: int = Field(
        2, ge=1, description="requests computed at once; the others wait their turn"
    )
    max_bytes: int = Field(20_000_000, ge=1, description="largest upload or JSON body, bytes")
    max_pixels: int = Field(50_000_000, ge=1, description="largest decoded image, pixels")
    texture_samples: int = Field(
        TEXTURE_SAMPLES,
        ge=0,
        description="visible pixels /reconstruct feeds the completer (uniform subsample; "
        "0 = all); the completer was warmed up on 150-6000",
    )
    mesh: Literal["fit", "regressor"] = Field(
        "fit",
        description="how /reconstruct makes each hand's mesh: fit (our hand fitted to the "
        "landmark network's keypoints and world landmarks) or regressor (regressor.onnx on "
        "HaMeR's crop of the hand's box, no fitting)",
    )
    keep_observed: bool = Field(
        True,
        description="/reconstruct's texture keeps the texels the photo shows (completed only "
        "where unseen, blended at the border); false returns the completer's output as is",
    )
    render_max_side: int = Field(
        1280,
        ge=0,
        description="back-projection and the overlay use the photo downscaled to this longer "
        "side (0 = full resolution); geometry is always in full-resolution pixels",
    )
    overlay_alpha: float = Field(0.8, ge=0.0, le=1.0, description="mesh opacity in the overlay")
    detector_tiling: Literal["never", "auto", "always"] = Field(
        "auto",
        description="palm detection on overlapping 2x2 and 3x3 tiles after the whole photo, "
        "for small hands: auto runs them only while fewer hands than wanted are found (for "
        "hands=one: none) and only on photos large enough to show the tiles more pixels; "
        "never is MediaPipe's whole-photo detector alone (bench/results/recall.md)",
    )
    detector_pose: Literal["never", "auto", "always"] = Field(
        "never",
        description="hand regions from the body (MediaPipe Holistic's pose -> wrist -> hand "
        "rect, models/mediapipe's pose networks) after the palm passes: auto runs it only "
        "while fewer hands than wanted are found (for hands=one: none), always on every "
        "photo without a box; either way only the pose's visible hands no found hand covers "
        "get landmark crops; never: no pose networks loaded (bench/results/recall.md)",
    )


def load_pipeline(
    settings: RuntimeSettings,
    model_dir: Path | None = None,
    frontend_dir: Path | None = None,
    threads: int | None = None,
    concurrency: int | None = None,
) -> Pipeline:
    """The models of `settings` opened and the pipeline built on them; each argument given
    overrides its setting (the batch door's command line does).

    Raises:
        ModelError: the model folder cannot be served (`load_models`).
    """
    s = settings
    models = load_models(
        model_dir or s.model_dir,
        threads or s.threads,
        frontend_dir or s.frontend_dir,
        s.ort_cache_dir,
        s.split_crops,
        pose=s.detector_pose != "never",
        spinning=s.spinning,
        runs_regressor=s.mesh == "regressor",
    )
    return Pipeline(
        models,
        s.texture_samples,
        s.render_max_side,
        s.overlay_alpha,
        concurrency or s.concurrency,
        s.keep_observed,
        s.mesh,
        frontend=FrontEndSettings(tiling=s.detector_tiling, pose=s.detector_pose),
    )
