"""HTTP adapter of the teleop service (FastAPI), served from process start whether or not the bus is up.

    GET  /healthz              {"status", "robot_id", "operator_id", "source", "bus", "loop", "takeover": phase,
                               last reason and counters, "hygiene": counters and gate state, "input": the source's
                               counters, "counters": the loop's} (no auth)
    GET  /v1/takeover          the takeover phase, the robot's last rejection reason, the counters
    POST /v1/takeover          ask the robot for a takeover (202; 409 naming the phase when there is no preview
                               yet or the robot is already held); the answer arrives on the bus: poll GET
    POST /v1/release           hand the robot back (202; 409 when it is not held)
    GET  /v1/calibration       the pivot routine's state: none | running (poses so far) | done (rho, wrist centre,
                               residual per side) | failed (error), and the calibration file
    POST /v1/calibration       {"duration_s": 5.0, "sides": ["left", "right"]}: run the controller-pivot routine
                               (paper eq. (21), Appendix A: keep the wrist still, turn the hand) (202; 409 while
                               the robot is held or a routine runs; 422 naming a bad field)
    WS   /v1/teleop/events     a JSON frame {"type": "takeover", "phase", "last_reason", "robot_mode",
                               "calibration"} on every change, for the operator's app (a headset shows why a
                               takeover was rejected); the bridge socket pushes the same frames
    WS   /v1/teleop/ws         the websocket input bridge (``bridge.py``), when the source is ``bridge``

/v1/* and the websockets need the API key when one is set (the service kit's dependency / handshake check).
"""

from __future__ import annotations

import asyncio
import json
from typing import Callable, Literal

from fastapi import APIRouter, Depends, FastAPI, HTTPException, WebSocket, WebSocketDisconnect
from pydantic import BaseModel, ConfigDict, Field

from services.kit import api_key_dependency, websocket_authorized
from services.teleop.bridge import bridge_router
from services.teleop.calibration_routine import DEFAULT_DURATION_S
from services.teleop.session import HELD, ServiceState, TakeoverSession
from services.teleop.sources import QueuedSource

EVENT_POLL_S = 0.05
IDLE = {"phase": "idle", "last_reason": "", "robot_mode": ""}  # before the loop's first tick


class CalibrationRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    duration_s: float = Field(DEFAULT_DURATION_S, ge=0.5, le=60.0)
    sides: list[Literal["left", "right"]] = Field(default_factory=lambda: ["left", "right"], min_length=1)


def _takeover(state: ServiceState) -> dict:
    return state.snapshot().get("takeover", dict(IDLE))


def takeover_frame(state: ServiceState) -> dict:
    """What the operator's app is pushed on every change (events socket, bridge socket)."""
    t = _takeover(state)
    return {"type": "takeover", "phase": t.get("phase", "idle"), "last_reason": t.get("last_reason", ""),
            "robot_mode": t.get("robot_mode", ""), "calibration": t.get("calibration", {"state": "none"})}


def create_app(state: ServiceState, takeover: TakeoverSession, *, api_key: str | None = None,
               bus_state: Callable[[], str] | None = None, bridge: QueuedSource | None = None) -> FastAPI:
    app = FastAPI(title="EgoWild2Dex teleop", version="1",
                  openapi_url=None if api_key else "/openapi.json")  # with a key: no open schema or docs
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

    @v1.get("/calibration")
    def calibration_state() -> dict:
        return takeover.calibration.status()

    @v1.post("/calibration", status_code=202)
    def calibrate(body: CalibrationRequest | None = None) -> dict:
        body = body or CalibrationRequest()
        phase = state.phase
        if phase in HELD:
            raise HTTPException(409, detail=f"calibration: the robot is {phase} by this operator: release it first")
        try:
            takeover.calibration.start(body.duration_s, body.sides)
        except RuntimeError as e:
            raise HTTPException(409, detail=str(e)) from None
        return {"started": True, "duration_s": body.duration_s, "sides": body.sides}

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
                frame = takeover_frame(state)
                if frame != last:
                    await ws.send_text(json.dumps(frame))
                    last = frame
                await asyncio.sleep(EVENT_POLL_S)
        except (WebSocketDisconnect, RuntimeError):
            pass

    if bridge is not None:
        app.include_router(bridge_router(bridge, api_key, default_operator=state.operator_id,
                                         status=lambda: takeover_frame(state)))
    return app
