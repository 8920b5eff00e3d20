"""HTTP adapter of the teleop service (FastAPI), served from process start whether or not the bus is up.

    GET  /healthz              {"status", "robot_id", "operator_id", "source", "bus", "loop", "takeover": phase,
                               last reason and counters, "hygiene": counters and gate state, "input": the source's
                               counters, "counters": the loop's} (no auth)
    GET  /v1/takeover          the takeover phase, the robot's last rejection reason, the counters
    POST /v1/takeover          ask the robot for a takeover (202; 409 naming the phase when there is no preview
                               yet or the robot is already held); the answer arrives on the bus: poll GET
    POST /v1/release           hand the robot back (202; 409 when it is not held)
    WS   /v1/teleop/events     a JSON frame {"type": "takeover", "phase", "last_reason", "robot_mode"} on every
                               change, for the operator's app (a headset shows why a takeover was rejected)
    WS   /v1/teleop/ws         the websocket input bridge (``bridge.py``), when the source is ``bridge``

/v1/* and the websockets need the API key when one is set (the service kit's dependency / handshake check).
"""

from __future__ import annotations

import asyncio
import json
from typing import Callable

from fastapi import APIRouter, Depends, FastAPI, HTTPException, WebSocket, WebSocketDisconnect

from services.kit import api_key_dependency, websocket_authorized
from services.teleop.bridge import bridge_router
from services.teleop.session import HELD, ServiceState, TakeoverSession
from services.teleop.sources import QueuedSource

EVENT_POLL_S = 0.05
IDLE = {"phase": "idle", "last_reason": "", "robot_mode": ""}  # before the loop's first tick


def _takeover(state: ServiceState) -> dict:
    return state.snapshot().get("takeover", dict(IDLE))


def create_app(state: ServiceState, takeover: TakeoverSession, *, api_key: str | None = None,
               bus_state: Callable[[], str] | None = None, bridge: QueuedSource | None = None) -> FastAPI:
    app = FastAPI(title="EgoWild2Dex teleop", version="1")
    v1 = APIRouter(prefix="/v1", dependencies=[Depends(api_key_dependency(api_key))])

    @app.get("/healthz")
    def healthz() -> dict:
        return {"status": "ok", "robot_id": state.robot_id, "operator_id": state.operator_id,
                "source": state.source, "bus": bus_state() if bus_state else "disabled", "loop": state.loop,
                **{"takeover": dict(IDLE), "hygiene": {}, "input": {}, "counters": {}, **state.snapshot()}}

    @v1.get("/takeover")
    def takeover_state() -> dict:
        return _takeover(state)

    @v1.post("/takeover", status_code=202)
    def request_takeover() -> dict:
        phase = state.phase
        if phase == "idle":
            raise HTTPException(409, detail="takeover: no preview yet (phase idle: waiting for the robot's "
                                            "observation and tracked operator input)")
        if phase in HELD:
            raise HTTPException(409, detail=f"takeover: already {phase}")
        takeover.request()
        return {"requested": True, "phase": phase}

    @v1.post("/release", status_code=202)
    def release() -> dict:
        phase = state.phase
        if phase not in HELD:
            raise HTTPException(409, detail=f"release: the robot is not held by this operator (phase {phase})")
        takeover.release()
        return {"released": True, "phase": phase}

    app.include_router(v1)

    @app.websocket("/v1/teleop/events")
    async def events(ws: WebSocket) -> None:
        if not websocket_authorized(ws, api_key):
            await ws.close(code=1008, reason="missing or wrong API key")
            return
        await ws.accept()
        last = None
        try:
            while True:
                t = _takeover(state)
                now = (t.get("phase"), t.get("last_reason", ""), t.get("robot_mode", ""))
                if now != last:
                    await ws.send_text(json.dumps({"type": "takeover", "phase": now[0], "last_reason": now[1],
                                                   "robot_mode": now[2]}))
                    last = now
                await asyncio.sleep(EVENT_POLL_S)
        except (WebSocketDisconnect, RuntimeError):
            pass

    if bridge is not None:
        app.include_router(bridge_router(bridge, api_key, default_operator=state.operator_id))
    return app
