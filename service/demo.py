"""The demo page: GET / serves service/static/index.html, GET /static/{path} its assets.

Everything the page loads ships inside the package (service/static/, three.js vendored
under vendor/three/), so the page works offline and from an installed wheel. The files
are located relative to this module, not the working directory. Routes are left out of
the OpenAPI schema: /docs documents the API, not the page.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

STATIC_DIR = Path(__file__).resolve().parent / "static"

# ES modules must come with a JavaScript type; the platform's mimetypes table may not know .mjs.
_MEDIA_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".txt": "text/plain; charset=utf-8",
}

# The page is small and changes with the package: revalidate instead of caching stale JS.
_HEADERS = {"Cache-Control": "no-cache"}

router = APIRouter(tags=["demo"])


def static_file(relative: str) -> Path:
    """Resolve a path under STATIC_DIR, refusing anything that escapes it or is not a file."""
    candidate = (STATIC_DIR / relative).resolve()
    if not candidate.is_relative_to(STATIC_DIR) or not candidate.is_file():
        raise HTTPException(status_code=404, detail=f"No static file {relative!r}.")
    return candidate


def _file_response(path: Path) -> FileResponse:
    media_type = _MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream")
    return FileResponse(path, media_type=media_type, headers=_HEADERS)


@router.get("/", include_in_schema=False)
def demo_page() -> FileResponse:
    """The single-page demo."""
    return _file_response(static_file("index.html"))


@router.get("/static/{relative:path}", include_in_schema=False)
def demo_asset(relative: str) -> FileResponse:
    """A page asset (JS, CSS, vendored libraries and their licenses)."""
    return _file_response(static_file(relative))
