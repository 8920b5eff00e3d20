"""The websocket bridge for headset apps: a FastAPI route over ``bridge_protocol.BridgeSession`` (thin).

    source = QueuedSource("bridge")                       # an InputSource for the teleop loop, a sink for the bridge
    app.include_router(bridge_router(source, api_key))    # WS /v1/teleop/ws?operator=<id>

Auth: the service kit's API key (``Authorization: Api-Key <key>`` or ``Bearer <key>`` on the handshake); a
handshake without it is refused with close code 1008 (before the upgrade: HTTP 403 to a real client). A bad
operator id is answered with an error frame naming ``operator``, then closed with 1008. Every bad frame is answered
with an error naming the field and the connection keeps serving; the protocol is in ``services/teleop/README.md``.
With ``status`` (the teleop service passes its takeover frame), the bridge also pushes ``{"type": "takeover",
"phase", "last_reason", "robot_mode", "calibration"}`` (JSON text) on every change, so a headset shows why a
takeover was rejected or how its calibration went without a second socket.

``bridge_app(source, api_key)`` is the bridge on its own (plus ``GET /healthz`` with the sink's counters), for tests
and for trying a headset app against it; the teleop service mounts ``bridge_router`` in its own app.
"""

from __future__ import annotations

import asyncio
import json
import logging
from typing import Callable

from fastapi import APIRouter, FastAPI, WebSocket, WebSocketDisconnect

from services.kit import websocket_authorized
from services.teleop.bridge_protocol import BridgeSession
from services.teleop.sources import PacketSink, QueuedSource
from shared.kit import RateLimitedLog
from shared.kit.types import ID_RE

log = logging.getLogger("ew2d.teleop.bridge")
PATH = "/v1/teleop/ws"
STATUS_POLL_S = 0.05


def bridge_router(sink: PacketSink, api_key: str | None, *, path: str = PATH,
                  default_operator: str = "headset", status: Callable[[], dict] | None = None) -> APIRouter:
    """The bridge route: each connection's valid packets go to ``sink`` (stamped with ``sink.now_ns()``)."""
    router = APIRouter()
    log_bad = RateLimitedLog(log)

    @router.websocket(path)
    async def operator_bridge(ws: WebSocket, operator: str = default_operator) -> None:
        if not websocket_authorized(ws, api_key):
            await ws.close(code=1008, reason="missing or wrong API key")
            return
        await ws.accept()
        if not ID_RE.match(operator):
            await ws.send_text(json.dumps({"type": "error", "field": "operator", "seq": None,
                                           "error": f"operator: must match [A-Za-z0-9_.-]{{1,64}}, got {operator!r}"}))
            await ws.close(code=1008, reason="bad operator id")
            return
        session = BridgeSession(sink, operator)
        log.info("bridge: operator %s connected (%s)", operator, session.stream)
        lock = asyncio.Lock()  # the receive loop's replies and the status pusher share the socket

        async def send(reply: str | bytes) -> None:
            async with lock:
                await (ws.send_bytes(reply) if isinstance(reply, bytes) else ws.send_text(reply))

        async def push_status() -> None:
            last = None
            while True:
                frame = status()
                if frame != last:
                    await send(json.dumps(frame))
                    last = frame
                await asyncio.sleep(STATUS_POLL_S)

        await send(session.hello())
        pusher = asyncio.create_task(push_status()) if status is not None else None
        try:
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                frame, errors = msg.get("bytes"), session.errors
                reply = session.handle(frame if frame is not None else msg.get("text") or "")
                if reply is not None:
                    if session.errors > errors:
                        log_bad(logging.WARNING, "bridge %s: bad frame: %s", operator, session.last_error)
                    await send(reply)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            if pusher is not None:
                pusher.cancel()
        log.info("bridge: operator %s disconnected after %d packets, %d bad frames", operator, session.received,
                 session.errors)

    return router


def bridge_app(source: QueuedSource, api_key: str | None = None) -> FastAPI:
    """The bridge alone: ``WS /v1/teleop/ws`` and ``GET /healthz`` (open: the source's counters)."""
    app = FastAPI(title="EgoWild2Dex teleop bridge", version="1")
    app.include_router(bridge_router(source, api_key))

    @app.get("/healthz")
    def healthz() -> dict:
        return {"status": "ok", "source": source.stats()}

    return app
