"""The websocket bridge for headset apps (FastAPI TestClient): hello, JSON and msgpack input frames become
packets with the device stamp, seq and a per-connection stream; bad auth is refused with 1008; every bad frame is
answered with an error naming the field and the connection keeps serving; ping answers the counters."""

from __future__ import annotations

import json

import msgpack
import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from services.teleop.bridge import PATH, bridge_app
from services.teleop.sources import QueuedSource
from tests.conftest import REPO
from tests.teleop.helpers import T0, ManualClock

AUTH = {"authorization": "Api-Key k3y"}


def without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


def frame(seq, **change) -> dict:
    f = {"seq": seq, "stamp_ns": T0 + seq,
         "left": {"pos": [0.1, 0.2, 0.3], "quat_wxyz": [1.0, 0.0, 0.0, 0.0], "tracked": True,
                  "fingers": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]},
         "right": {"pos": [0.1, -0.2, 0.3], "quat_wxyz": [0.0, 0.0, 0.0, 1.0], "fingers": [0.9, 0.8]},
         "buttons": {"engage": True, "trigger": 0.5}}
    f.update(change)
    return f


@pytest.fixture
def bridge():
    clock = ManualClock()
    source = QueuedSource("bridge", clock=clock)
    with TestClient(bridge_app(source, api_key="k3y")) as client:
        yield client, source, clock


def test_json_and_msgpack_frames_become_packets(bridge):
    client, source, clock = bridge
    with client.websocket_connect(f"{PATH}?operator=quest1", headers=AUTH) as ws:
        hello = json.loads(ws.receive_text())
        assert hello["protocol"] == "ew2d.teleop.bridge" and hello["operator_id"] == "quest1"
        assert hello["encodings"] == ["json", "msgpack"] and hello["rate_hz"] == 90.0
        ws.send_text(json.dumps(frame(1)))
        ws.send_text(json.dumps({"type": "ping", "stamp_ns": 41}))
        assert json.loads(ws.receive_text())["received"] == 1  # frames are handled in order: frame 1 is in
        clock.advance(11)
        ws.send_bytes(msgpack.packb(without(frame(2), "stamp_ns") | {"stamp_s": 12.5}))
        ws.send_text(json.dumps({"type": "ping", "stamp_ns": 42}))
        pong = json.loads(ws.receive_text())
        assert (pong["type"], pong["stamp_ns"], pong["received"], pong["errors"]) == ("pong", 42, 2, 0)
    first, second = source.poll()
    assert (first.seq, first.device_ns, first.arrival_ns, first.operator_id) == (1, T0 + 1, T0, "quest1")
    assert (second.seq, second.device_ns, second.arrival_ns) == (2, 12_500_000_000, T0 + 11_000_000)
    assert first.transport == "bridge" and first.stream == second.stream and first.stream.startswith("bridge-")
    np.testing.assert_array_equal(first.left.fingers, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_array_equal(second.right.quat_wxyz, [0.0, 0.0, 0.0, 1.0])
    assert first.right.tracked and dict(second.buttons) == {"engage": 1.0, "trigger": 0.5}


def test_each_connection_is_its_own_stream(bridge):
    client, source, _ = bridge
    streams = []
    for _ in range(2):
        with client.websocket_connect(PATH, headers=AUTH) as ws:
            ws.receive_text()
            ws.send_text(json.dumps(frame(1)))
            ws.send_text(json.dumps({"type": "ping"}))
            ws.receive_text()
        streams += [p.stream for p in source.poll()]
    assert len(set(streams)) == 2 and source.stats()["received"] == 2


def test_a_handshake_without_the_key_is_refused_with_1008(bridge):
    client, source, _ = bridge
    for headers in ({}, {"authorization": "Api-Key wrong"}):
        with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(PATH, headers=headers):
            pass
        assert refused.value.code == 1008
    with client.websocket_connect(PATH, headers={"authorization": "Bearer k3y"}) as ws:
        assert json.loads(ws.receive_text())["type"] == "hello"


def test_a_bad_operator_id_is_answered_then_closed(bridge):
    client, _, _ = bridge
    with client.websocket_connect(f"{PATH}?operator=a%20b", headers=AUTH) as ws:
        err = json.loads(ws.receive_text())
        assert err["field"] == "operator" and "must match" in err["error"]
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_text()
        assert closed.value.code == 1008


BAD = [
    ("{not json", "frame", "frame: not valid JSON"),
    ("[1, 2]", "frame", "frame: the top level must be a map"),
    (frame(-4), "seq", "seq: expected an integer in [0, 2^63)"),
    (frame(1) | {"seq": "7"}, "seq", "seq: expected an integer"),
    (without(frame(1), "right"), "right", "right: missing"),
    (frame(1, stamp_s=1.0), "stamp_ns", "stamp_ns: give exactly one of stamp_ns"),
    (frame(1, lft={}), "lft", "lft: unknown field"),
    (frame(1, left={"pos": [0, 0], "quat_wxyz": [1, 0, 0, 0]}), "left.pos", "left.pos: expected 3 numbers"),
    (frame(1, left={"pos": [0, 0, 0], "quat_wxyz": [0.5, 0, 0, 0]}), "left.quat_wxyz", "must be unit length"),
    (frame(1, right={"quat_wxyz": [1, 0, 0, 0]}), "right.pos", "right.pos: missing"),
    (frame(1, right={"pos": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0], "tracked": 1}), "right.tracked",
     "right.tracked: expected true or false"),
    (frame(1, right={"pos": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0], "grip": 1}), "right.grip", "unknown field"),
    (frame(1, left={"pos": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0], "fingers": [0.1] * 40}), "left.fingers",
     "left.fingers: expected 1..32 numbers"),
    ('{"seq": 1, "stamp_ns": 1, "left": {"pos": [NaN, 0, 0], "quat_wxyz": [1, 0, 0, 0]}, "right": {}}',
     "left.pos", "left.pos: contains NaN or inf"),
    (frame(1, buttons={"engage": "yes"}), "buttons.engage", "buttons.engage: expected a finite number"),
    (frame(1, type="pose"), "type", "type: expected 'input' or 'ping'"),
    (frame(1, left={"pos": [10**400, 0, 0], "quat_wxyz": [1, 0, 0, 0]}), "left.pos", "expected a list of numbers"),
    (frame(1, buttons=[1.0]), "buttons", "buttons: expected a map of name -> number"),
]


@pytest.mark.parametrize("bad, field, text", BAD, ids=[b[1] + str(i) for i, b in enumerate(BAD)])
def test_a_bad_frame_is_answered_with_the_field_and_the_connection_keeps_serving(bridge, bad, field, text):
    client, source, _ = bridge
    with client.websocket_connect(PATH, headers=AUTH) as ws:
        ws.receive_text()
        ws.send_text(bad if isinstance(bad, str) else json.dumps(bad))
        err = json.loads(ws.receive_text())
        assert err["type"] == "error" and err["field"] == field and text in err["error"], err
        ws.send_text(json.dumps(frame(2)))  # still serving
        ws.send_text(json.dumps({"type": "ping"}))
        assert json.loads(ws.receive_text())["received"] == 1
    assert [p.seq for p in source.poll()] == [2]
    s = source.stats()
    assert s["rejected_invalid"] == 1 and field in s["last_error"]


def test_bad_binary_frames_are_answered_in_msgpack(bridge):
    client, _, _ = bridge
    with client.websocket_connect(PATH, headers=AUTH) as ws:
        ws.receive_text()
        ws.send_bytes(b"\xc1")  # never used in msgpack
        err = msgpack.unpackb(ws.receive_bytes())
        assert err["field"] == "frame" and err["error"].startswith("frame: not valid msgpack")
        ws.send_bytes(msgpack.packb(frame(5, left={"pos": [0, 0, 0], "quat_wxyz": [2, 0, 0, 0]})))
        err = msgpack.unpackb(ws.receive_bytes())
        assert (err["field"], err["seq"]) == ("left.quat_wxyz", 5)
        ws.send_bytes(b"\x00" * (70 << 10))
        assert msgpack.unpackb(ws.receive_bytes())["error"].startswith("frame: 71680 bytes, above the limit")


def test_an_untracked_side_may_leave_out_its_pose(bridge):
    client, source, _ = bridge
    with client.websocket_connect(PATH, headers=AUTH) as ws:
        ws.receive_text()
        ws.send_text(json.dumps(frame(1, left={"tracked": False})))
        ws.send_text(json.dumps({"type": "ping"}))
        ws.receive_text()
    (p,) = source.poll()
    assert not p.left.tracked and p.right.tracked
    assert client.get("/healthz").json()["source"]["received"] == 1


def test_the_readme_example_frame_is_accepted(bridge):
    client, source, _ = bridge
    readme = (REPO / "services" / "teleop" / "README.md").read_text(encoding="utf-8")
    example = readme.split("```json\n", 1)[1].split("```", 1)[0]
    with client.websocket_connect(PATH, headers=AUTH) as ws:
        ws.receive_text()
        ws.send_text(example)
        ws.send_text(json.dumps({"type": "ping"}))
        assert json.loads(ws.receive_text())["errors"] == 0
    (p,) = source.poll()
    assert (p.seq, p.right.tracked, dict(p.buttons)["menu"]) == (1042, False, 0.0)
