"""Prometheus metrics of one app: requests, latency, errors by status code, stage timings.

Each app owns its `CollectorRegistry` (two apps in one process, as in the tests, do not
collide). Requests are labelled by route template (`/reconstruct`, never a raw path, so a
scanner cannot blow up the label set); paths that match no route count as `other`.

- `handtex_requests_total{method, endpoint, status}`
- `handtex_request_duration_seconds{endpoint}` (histogram)
- `handtex_errors_total{endpoint, status}` (every 4xx and 5xx)
- `handtex_stage_duration_seconds{stage}` (histogram of the pipeline stages)
- `handtex_samples` (histogram of the texture samples per /reconstruct)
- `handtex_models_ready` (gauge, 1 once the models are loaded and warmed up)
"""

from __future__ import annotations

import time

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
SAMPLE_BUCKETS = (0, 100, 500, 1000, 2000, 4000, 8000, 16000, 50000, 100000)


class Metrics:
    """The collectors, and the text exposition for /metrics."""

    content_type = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter(
            "handtex_requests_total",
            "HTTP requests answered",
            ["method", "endpoint", "status"],
            registry=r,
        )
        self.latency = Histogram(
            "handtex_request_duration_seconds",
            "HTTP request latency",
            ["endpoint"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.errors = Counter(
            "handtex_errors_total", "HTTP 4xx and 5xx answers", ["endpoint", "status"], registry=r
        )
        self.stages = Histogram(
            "handtex_stage_duration_seconds",
            "pipeline stage latency",
            ["stage"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.samples = Histogram(
            "handtex_samples",
            "texture samples per /reconstruct",
            buckets=SAMPLE_BUCKETS,
            registry=r,
        )
        self.ready = Gauge("handtex_models_ready", "1 once models are loaded and warm", registry=r)

    def observe_request(self, method: str, endpoint: str, status: int, seconds: float) -> None:
        self.requests.labels(method, endpoint, str(status)).inc()
        self.latency.labels(endpoint).observe(seconds)
        if status >= 400:
            self.errors.labels(endpoint, str(status)).inc()

    def observe_stages(self, timings_ms: dict[str, float]) -> None:
        for stage, ms in timings_ms.items():
            if stage != "total":
                self.stages.labels(stage).observe(ms / 1000.0)

    def exposition(self) -> bytes:
        return generate_latest(self.registry)


def route_template(app, scope: Scope) -> str:
    """The path template of the route `scope` matches, or "other"."""
    for route in getattr(app, "routes", ()):
        match, _ = route.matches(scope)
        if match == Match.FULL:
            return getattr(route, "path", "other")
    return "other"


class MetricsMiddleware:
    """ASGI middleware: times every HTTP request and counts it by route and status."""

    def __init__(self, app: ASGIApp, metrics: Metrics, router) -> None:
        self.app = app
        self.metrics = metrics
        self.router = router

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = 500

        async def send_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            endpoint = route_template(self.router, scope)
            self.metrics.observe_request(
                scope["method"], endpoint, status, time.perf_counter() - start
            )
