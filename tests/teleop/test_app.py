"""The teleop HTTP adapter on its own (FastAPI TestClient, a real TakeoverSession behind it): takeover and
release answered by phase with the reason named, the events websocket reporting each phase change, the API key
on /v1/* and the websockets, the input bridge mounted for the bridge source only; the session imports no
transport."""

from __future__ import annotations

import subprocess
import sys

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from services.teleop.app import create_app
from services.teleop.hygiene import InputHygiene
from services.teleop.retarget import RetargetConfig, Retargeter
from services.teleop.session import ServiceState, SessionConfig, TakeoverSession
from services.teleop.sources import QueuedSource
from tests.conftest import REPO

KEY = {"Authorization": "Api-Key k"}


def make(bridge=None):
    state = ServiceState("robot0", "op1", "bridge" if bridge else "zenoh")
    session = TakeoverSession(Retargeter(RetargetConfig().with_dt(1 / 30)), InputHygiene(),
                              SessionConfig(operator_id="op1"))
    return state, session, TestClient(create_app(state, session, api_key="k", bridge=bridge))


def phase(state: ServiceState, name: str, reason: str = "") -> None:
    state.update({"takeover": {"phase": name, "last_reason": reason, "robot_mode": "policy"}})


def test_takeover_and_release_are_answered_by_phase():
    state, session, client = make()
    r = client.post("/v1/takeover", headers=KEY)
    assert r.status_code == 409 and "phase idle" in r.json()["detail"]
    assert client.post("/v1/takeover").status_code in (401, 403)  # no key
    phase(state, "preview")
    assert client.post("/v1/takeover", headers=KEY).status_code == 202 and list(session._wishes) == ["request"]
    assert client.post("/v1/release", headers=KEY).status_code == 409
    phase(state, "engaged")
    assert client.post("/v1/takeover", headers=KEY).json()["detail"] == "takeover: already engaged"
    assert client.post("/v1/release", headers=KEY).status_code == 202 and list(session._wishes)[-1] == "release"
    h = client.get("/healthz").json()  # open, no key
    assert h["takeover"]["phase"] == "engaged" and h["bus"] == "disabled" and h["loop"] == "waiting_for_bus"


def test_the_events_websocket_reports_each_phase_change_with_the_reason():
    state, _, client = make()
    with client.websocket_connect("/v1/teleop/events", headers=KEY) as ws:
        assert ws.receive_json()["phase"] == "idle"
        phase(state, "preview", "rejected: robot is held by operator 'x'")
        got = ws.receive_json()
        assert got == {"type": "takeover", "phase": "preview", "robot_mode": "policy",
                       "last_reason": "rejected: robot is held by operator 'x'"}
    with pytest.raises(WebSocketDisconnect) as e, client.websocket_connect("/v1/teleop/events") as ws:
        ws.receive_json()
    assert e.value.code == 1008


def test_the_bridge_is_mounted_for_the_bridge_source_only():
    source = QueuedSource("bridge:op1")
    _, _, client = make(bridge=source)
    with client.websocket_connect("/v1/teleop/ws", headers=KEY) as ws:
        assert ws.receive_json()["type"] == "hello"
    _, _, plain = make()
    with pytest.raises(WebSocketDisconnect), plain.websocket_connect("/v1/teleop/ws", headers=KEY) as ws:
        ws.receive_json()


def test_the_session_imports_no_transport_or_web_framework():
    code = ("import sys, services.teleop.session, services.teleop.settings\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'zenoh', 'fastapi', 'uvicorn', 'mujoco', "
            "'torch', 'robot_runtime'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
