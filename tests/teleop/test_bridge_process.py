"""The bridge served by uvicorn in its own process (``serve_http``), a real websocket client: JSON and msgpack
frames at the headset's rate arrive, a bad frame is answered with its field and the connection keeps serving, a
handshake without the key is refused, SIGTERM ends the server with exit code 0."""

from __future__ import annotations

import json
import time

import httpx
import msgpack
import pytest
import websockets.sync.client
from websockets.exceptions import InvalidStatus

from services.teleop.bridge import PATH
from tests.conftest import spawn, stop, wait_line

KEY = "s3cret"


@pytest.fixture
def server():
    proc = spawn("tests.teleop.bridge_proc", "--api-key", KEY)
    try:
        url = wait_line(proc, "READY", timeout=60).split()[-1]
        yield proc, url
    finally:
        stop(proc)


def connect(url: str, key: str | None = KEY):
    headers = {"Authorization": f"Api-Key {key}"} if key else None
    return websockets.sync.client.connect(url.replace("http", "ws", 1) + PATH + "?operator=quest1",
                                          additional_headers=headers, proxy=None, compression=None)


def frame(seq: int) -> dict:
    t = time.time_ns()
    side = {"pos": [0.3, 0.2, 1.0 + 1e-3 * seq], "quat_wxyz": [1.0, 0.0, 0.0, 0.0], "fingers": [0.5] * 6}
    return {"seq": seq, "stamp_ns": t, "left": side, "right": side | {"tracked": seq % 2 == 0}}


def test_a_real_server_takes_json_and_msgpack_frames_and_survives_a_bad_one(server):
    proc, url = server
    with connect(url) as ws:
        assert json.loads(ws.recv())["type"] == "hello"
        for seq in range(90):  # one second of a headset at 90 Hz, alternating encodings, as fast as it goes
            ws.send(json.dumps(frame(seq)) if seq % 2 else msgpack.packb(frame(seq)))
        ws.send(json.dumps(frame(90) | {"left": {"pos": [0, 0, 0], "quat_wxyz": [0, 0, 0, 0]}}))
        err = json.loads(ws.recv())
        assert (err["type"], err["field"], err["seq"]) == ("error", "left.quat_wxyz", 90)
        ws.send(msgpack.packb(frame(91)))
        ws.send(msgpack.packb({"type": "ping", "stamp_ns": 7}))
        pong = msgpack.unpackb(ws.recv())
        assert (pong["type"], pong["stamp_ns"], pong["received"], pong["errors"]) == ("pong", 7, 91, 1)
    health = httpx.get(url + "/healthz", timeout=10).json()["source"]
    assert (health["received"], health["rejected_invalid"]) == (91, 1)
    assert "left.quat_wxyz" in health["last_error"]
    assert stop(proc) == 0


def test_a_handshake_without_the_key_is_refused(server):
    _, url = server
    for key in (None, "wrong"):
        with pytest.raises(InvalidStatus) as refused:
            connect(url, key)
        assert refused.value.response.status_code == 403  # close(1008) before the upgrade
    with connect(url) as ws:
        assert json.loads(ws.recv())["operator_id"] == "quest1"
