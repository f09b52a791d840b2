"""How refusals look: FastAPI handlers that always answer
`{"detail": "<one sentence saying what to fix>"}`.

The core's bad input (`handtex.runtime.errors.BadInput`) is answered with the status of its
kind (`STATUS`: 413 too large, 415 unsupported image, 422 otherwise); the door's own
refusals (API key, readiness, form fields) are `RequestError(status, message)`.

FastAPI's own 422 body is a list of pydantic error objects; `validation_handler` folds it into
one readable string ("side: Input should be 'right' or 'left', got 'middle'") so every 4xx
of the API has the same shape. Unexpected exceptions are logged and answered with a 500 that
says it is a server bug: bad input never gets there (the tests send every kind of it).
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from handtex.runtime.errors import BadInput, TooLarge, UnsupportedImage

log = logging.getLogger(__name__)

# Extra help for fields whose generic pydantic message would not say what to send.
_FIELD_HINTS = {
    "image": "send the photo as the multipart/form-data file field 'image'",
    "uv": "send 'uv' as a list of [u, v] pairs",
    "rgb": "send 'rgb' as a list of [r, g, b] triples",
}


BODY_HINTS = {
    "/reconstruct": "send multipart/form-data with the photo as file field 'image' "
    "(curl -F image=@hand.jpg)",
    "/complete-texture": 'send a JSON object {"uv": [[u, v], ...], "rgb": [[r, g, b], ...]}',
}


# The status of each kind of the core's bad input; any other kind is 422.
STATUS: dict[type[BadInput], int] = {TooLarge: 413, UnsupportedImage: 415}


def status_of(err: BadInput) -> int:
    """The HTTP status that answers `err`."""
    return next((code for kind, code in STATUS.items() if isinstance(err, kind)), 422)


class RequestError(Exception):
    """Bad input: the HTTP `status` and a message that says what to fix."""

    def __init__(self, status: int, message: str, headers: dict[str, str] | None = None):
        super().__init__(message)
        self.status = status
        self.message = message
        self.headers = headers


def _short(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validation_message(errors: list[dict]) -> str:
    """Pydantic/FastAPI error dicts -> one string, one clause per error (first five)."""
    clauses = []
    for err in errors[:5]:
        loc = [str(p) for p in err.get("loc", ()) if p not in ("body", "query", "form")]
        field = ".".join(loc) or "request"
        msg = str(err.get("msg", "invalid value"))
        kind = err.get("type", "")
        if kind == "missing":
            hint = _FIELD_HINTS.get(loc[0] if loc else "", "")
            clauses.append(f"{field}: required" + (f"; {hint}" if hint else ""))
            continue
        if kind in ("json_invalid", "model_attributes_type", "dict_type") and len(loc) <= 1:
            clauses.append(f"{field}: {msg}; send a JSON object")
            continue
        clause = f"{field}: {msg}"
        if "input" in err and kind not in ("missing",) and not isinstance(err["input"], dict):
            clause += f", got {_short(err['input'])}"
        clauses.append(clause)
    if len(errors) > 5:
        clauses.append(f"and {len(errors) - 5} more")
    return "; ".join(clauses)


async def request_error_handler(request: Request, exc: RequestError) -> JSONResponse:
    return JSONResponse({"detail": exc.message}, status_code=exc.status, headers=exc.headers)


async def bad_input_handler(request: Request, exc: BadInput) -> JSONResponse:
    return JSONResponse({"detail": exc.reason}, status_code=status_of(exc))


async def validation_handler(request: Request, exc: RequestValidationError) -> JSONResponse:
    return JSONResponse({"detail": validation_message(list(exc.errors()))}, status_code=422)


async def http_error_handler(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
    if exc.status_code == 400:
        # Starlette's "Invalid multipart data." / FastAPI's "error parsing the body" name no
        # fix; the content type the client sent tells which one to suggest.
        sent = request.headers.get("content-type", "none").split(";")[0]
        detail = (
            f"could not parse the request body ({detail.rstrip('.')}; content type "
            f"{sent}): {BODY_HINTS.get(request.url.path, 'check the body')}"
        )
    return JSONResponse({"detail": detail}, status_code=exc.status_code, headers=exc.headers)


async def unexpected_handler(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return JSONResponse(
        {
            "detail": "internal error: this is a bug in the service, not in your request "
            f"({type(exc).__name__}); please report it"
        },
        status_code=500,
    )


def install(app: FastAPI) -> None:
    """Register the handlers on `app`."""
    app.add_exception_handler(RequestError, request_error_handler)
    app.add_exception_handler(BadInput, bad_input_handler)
    app.add_exception_handler(RequestValidationError, validation_handler)
    app.add_exception_handler(StarletteHTTPException, http_error_handler)
    app.add_exception_handler(Exception, unexpected_handler)
