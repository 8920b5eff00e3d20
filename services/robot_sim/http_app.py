"""HTTP adapter of the robot_sim service (FastAPI), served from process start whether or not the bus is up.

    GET /healthz      {"status", "robot_id", "bus": connected|connecting|disabled, "control": waiting_for_bus |
                       running | stopped, "mode", "tick"} (no auth)
    GET /v1/status    the latest RobotStatus the runtime published (mode, tick, safety flags, counters);
                      503 with a detail while the control loop has not published one yet
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Callable

from fastapi import APIRouter, Depends, FastAPI, HTTPException

from services.kit import api_key_dependency
from shared.messages import RobotStatus


@dataclass
class ServiceState:
    """What the HTTP side reads: the control loop's phase and the newest RobotStatus (set from the runtime)."""

    robot_id: str
    control: str = "waiting_for_bus"
    latest: RobotStatus | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def on_status(self, msg: RobotStatus) -> None:
        with self._lock:
            self.latest = msg

    def snapshot(self) -> RobotStatus | None:
        with self._lock:
            return self.latest


def create_app(state: ServiceState, *, api_key: str | None = None,
               bus_state: Callable[[], str] | None = None) -> FastAPI:
    app = FastAPI(title="EgoWild2Dex robot_sim", version="1",
                  openapi_url=None if api_key else "/openapi.json")  # with a key: no open schema or docs
    v1 = APIRouter(prefix="/v1", dependencies=[Depends(api_key_dependency(api_key))])

    @app.get("/healthz")
    def healthz() -> dict:
        st = state.snapshot()
        return {"status": "ok", "robot_id": state.robot_id, "bus": bus_state() if bus_state else "disabled",
                "control": state.control, "mode": st.mode if st else None, "tick": st.tick if st else None}

    @v1.get("/status")
    def status() -> dict:
        st = state.snapshot()
        if st is None:
            raise HTTPException(503, detail=f"status: robot {state.robot_id} has not published a status yet "
                                            f"(control: {state.control})")
        return st.model_dump(mode="json", by_alias=True)

    app.include_router(v1)
    return app
