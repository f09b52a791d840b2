"""Service settings, read once from the environment (prefix `HANDTEX_`) by pydantic-settings.

Every limit a request can hit is here, with the default a person would choose; the error
messages name the variable that raises it. `HANDTEX_MODEL_DIR` defaults to the checkout's
`models/` when the service runs from a source tree (`make run`), else `./models`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

ENV_PREFIX = "HANDTEX_"
_CHECKOUT = Path(__file__).resolve().parents[1]


def default_model_dir() -> Path:
    """`models/` of the source checkout this package runs from, else `./models`."""
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "models").is_dir():
        return _CHECKOUT / "models"
    return Path("models")


class Settings(BaseSettings):
    """What `python -m service` serves and how; each field is `HANDTEX_<NAME>` in the env."""

    # An empty variable (compose's `${HANDTEX_API_KEY:-}`) counts as unset, not as "".
    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="ignore", env_ignore_empty=True)

    host: str = Field("127.0.0.1", description="interface to bind (0.0.0.0 in a container)")
    port: int = Field(8000, ge=0, le=65535, description="TCP port")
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
    concurrency: int = Field(
        2, ge=1, description="requests computed at once; the others wait their turn"
    )
    max_bytes: int = Field(20_000_000, ge=1, description="largest upload or JSON body, bytes")
    max_pixels: int = Field(50_000_000, ge=1, description="largest decoded image, pixels")
    max_samples: int = Field(100_000, ge=1, description="most samples per /complete-texture")
    texture_samples: int = Field(
        4000,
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
    api_key: SecretStr | None = Field(
        None, description="if set, POST endpoints need it in X-API-Key or Authorization: Bearer"
    )
    log_level: str = Field("info", description="uvicorn and service log level")

    def limits(self) -> dict[str, int]:
        """The request limits, for /v1/info."""
        return {
            "max_bytes": self.max_bytes,
            "max_pixels": self.max_pixels,
            "max_samples": self.max_samples,
        }


def env_name(field: str) -> str:
    """The environment variable that sets `field` (for messages)."""
    return f"{ENV_PREFIX}{field.upper()}"
