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
                       "last_reason": "rejected: robot is held by operator 'x'", "calibration": {"state": "none"}}
    with pytest.raises(WebSocketDisconnect) as e, client.websocket_connect("/v1/teleop/events") as ws:
        ws.receive_json()
    assert e.value.code == 1008


def test_the_bridge_is_mounted_for_the_bridge_source_only_and_pushes_the_rejection_reason():
    source = QueuedSource("bridge:op1")
    state, _, client = make(bridge=source)
    with client.websocket_connect("/v1/teleop/ws", headers=KEY) as ws:
        assert ws.receive_json()["type"] == "hello"
        assert ws.receive_json()["phase"] == "idle"
        phase(state, "preview", "rejected: left_joint2 off by 0.500 (tolerance 0.35)")
        got = ws.receive_json()
        assert got["type"] == "takeover" and got["last_reason"] == "rejected: left_joint2 off by 0.500 (tolerance 0.35)"
        ws.send_json({"type": "ping", "stamp_ns": 5})  # replies and pushed frames share the socket
        pong = ws.receive_json()
        assert pong["type"] == "pong" and pong["stamp_ns"] == 5
    _, _, plain = make()
    with pytest.raises(WebSocketDisconnect), plain.websocket_connect("/v1/teleop/ws", headers=KEY) as ws:
        ws.receive_json()


def test_the_session_imports_no_transport_or_web_framework():
    code = ("import sys, services.teleop.session, services.teleop.settings\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'zenoh', 'fastapi', 'uvicorn', 'mujoco', "
            "'torch', 'robot_runtime'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_calibration_routes_validate_and_refuse_while_the_robot_is_held():
    state, session, client = make()
    assert client.get("/v1/calibration", headers=KEY).json()["state"] == "none"
    r = client.post("/v1/calibration", headers=KEY, json={"duration_s": 0.1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "duration_s"
    r = client.post("/v1/calibration", headers=KEY, json={"sides": ["middle"]})
    assert r.status_code == 422 and "sides" in r.json()["detail"][0]["loc"]
    assert client.post("/v1/calibration", headers=KEY, json={"lefty": 1}).status_code == 422
    phase(state, "engaged")
    r = client.post("/v1/calibration", headers=KEY)
    assert r.status_code == 409 and "release it first" in r.json()["detail"]
    phase(state, "preview")
    assert client.post("/v1/calibration", headers=KEY, json={"duration_s": 2, "sides": ["left"]}).status_code == 202
    r = client.post("/v1/calibration", headers=KEY)
    assert r.status_code == 409 and "already running" in r.json()["detail"]
    assert session.calibration.running
