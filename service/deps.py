"""What the routes depend on: the loaded pipeline and its readiness (`ServiceState`), and
the API key (`api_key_dependency`).

Models load and warm up in a background thread when the app starts, so /healthz answers at
once and /readyz turns 200 when the models are ready; a compute route asked before that
gets 503 + Retry-After (`ServiceState.require_pipeline`).
"""

from __future__ import annotations

import logging
import secrets
import threading

import numpy as np
from fastapi import Depends
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from handtex.runtime.encode import TopologyCache, png_bytes
from handtex.runtime.glb import reconstruction_glb
from handtex.runtime.models import ModelError
from handtex.runtime.pipeline import Pipeline
from handtex.runtime.settings import load_pipeline
from service.config import Settings
from service.errors import RequestError
from service.metrics import Metrics

log = logging.getLogger(__name__)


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
            pipeline = load_pipeline(s)
            ms = pipeline.models.warm_up()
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
            raise NotReady(why)
        return self.pipeline


class NotReady(RequestError):
    def __init__(self, why: str):
        super().__init__(503, why, headers={"Retry-After": "1"})


def api_key_dependency(settings: Settings):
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
