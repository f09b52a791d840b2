"""Request body size limit, enforced while the body streams in (ASGI middleware).

A request that declares a `Content-Length` over the limit is answered 413 before a byte of
its body is read; one that streams (chunked) is cut off with 413 as soon as it passes the
limit, so an oversized upload never sits in memory or on disk. The limit is the image limit
(`HANDTEX_MAX_BYTES`) plus `FORM_OVERHEAD` for the multipart framing and form fields; the
routes check the image part itself against `HANDTEX_MAX_BYTES` exactly.
"""

from __future__ import annotations

import json

from fastapi import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from handtex.runtime.images import too_large_message

FORM_OVERHEAD = 1 << 20


class BodyLimitMiddleware:
    """Refuse HTTP request bodies over `max_bytes` + FORM_OVERHEAD with 413."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.limit = max_bytes + FORM_OVERHEAD

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", ())).get(b"content-length")
        if declared is not None:
            try:
                size = int(declared)
            except ValueError:
                await self._reply(send, 400, "Content-Length header is not a number")
                return
            if size > self.limit:
                await self._reply(send, 413, too_large_message(size, self.max_bytes))
                return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.limit:
                    # Raised inside the route's body parsing: FastAPI passes HTTPException on.
                    raise HTTPException(413, too_large_message(None, self.max_bytes))
            return message

        await self.app(scope, counted, send)

    @staticmethod
    async def _reply(send: Send, status: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
            (b"connection", b"close"),
        ]
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})
