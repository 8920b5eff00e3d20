"""Request-size limit for the HTTP services (ASGI middleware): a body over the limit is refused with 413 naming
``body`` before the app reads it into memory, whether it declares a Content-Length or arrives chunked.

    app.add_middleware(BodyLimit, limit=16 << 20)
"""

from __future__ import annotations

from fastapi.responses import JSONResponse


class BodyLimit:
    def __init__(self, app, limit: int):
        if limit <= 0:
            raise ValueError(f"limit: must be > 0 bytes, got {limit}")
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            return await self._reject(scope, send, int(declared))
        messages, size = [], 0
        while True:  # buffer the body, refusing as soon as it passes the limit
            msg = await receive()
            messages.append(msg)
            size += len(msg.get("body", b""))
            if size > self.limit:
                return await self._reject(scope, send, size)
            if msg["type"] != "http.request" or not msg.get("more_body"):
                break

        async def replay():
            return messages.pop(0) if messages else await receive()

        return await self.app(scope, replay, send)

    async def _reject(self, scope, send, size: int):
        resp = JSONResponse({"detail": f"body: {size} bytes exceed the {self.limit}-byte limit"}, status_code=413)
        await resp(scope, None, send)
