"""API-key auth for FastAPI: one dependency for routes (401 with a detail naming the header), one check for
websocket handshakes. Keys are sent as ``Authorization: Api-Key <key>`` or ``Authorization: Bearer <key>``."""

from __future__ import annotations

from typing import Callable

from fastapi import HTTPException, Request, WebSocket

from shared.kit.auth import REFUSED as DETAIL
from shared.kit.auth import authorized


def api_key_dependency(api_key: str | None) -> Callable[[Request], None]:
    """A dependency for ``APIRouter(dependencies=[Depends(api_key_dependency(key))])``; a no-op without a key."""

    def check(request: Request) -> None:
        if not authorized(request.headers.get("authorization"), api_key):
            raise HTTPException(401, detail=DETAIL, headers={"WWW-Authenticate": "Bearer"})

    return check


def control_plane_dependency(api_key: str | None, what: str = "control-plane routes") -> Callable[[Request], None]:
    """For routes that change what drives the robot (checkpoint swap, reset): off (403) unless a key is configured,
    then the key is required (401)."""

    def check(request: Request) -> None:
        if api_key is None:
            raise HTTPException(403, detail=f"authorization: {what} are off: start the service with an API key "
                                            "(--api-key) to enable them")
        if not authorized(request.headers.get("authorization"), api_key):
            raise HTTPException(401, detail=DETAIL, headers={"WWW-Authenticate": "Bearer"})

    return check


def websocket_authorized(ws: WebSocket, api_key: str | None) -> bool:
    """True when the handshake carries the key (or none is configured); refuse with ``ws.close(1008)`` if not."""
    return authorized(ws.headers.get("authorization"), api_key)
