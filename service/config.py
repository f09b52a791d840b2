"""Service settings, read once from the environment (prefix `HANDTEX_`) by pydantic-settings.

Every limit a request can hit is here or in the core's `RuntimeSettings` (model folders,
bytes and pixels of a photo, the pipeline's choices), with the default a person would
choose; the error messages name the variable that raises it.
"""

from __future__ import annotations

from pydantic import Field, SecretStr

from handtex.runtime.settings import RuntimeSettings


class Settings(RuntimeSettings):
    """What `python -m service` serves and how: the core's settings (`RuntimeSettings`) and
    the HTTP door's own; each field is `HANDTEX_<NAME>` in the env."""

    host: str = Field("127.0.0.1", description="interface to bind (0.0.0.0 in a container)")
    port: int = Field(8000, ge=0, le=65535, description="TCP port")
    max_samples: int = Field(100_000, ge=1, description="most samples per /complete-texture")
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
