"""The dedicated openpi websocket server (``ws_server.OpenpiServer``) through the unmodified openpi client: auth at
the handshake, metadata on connect, chunks, bad observations raised by the client naming the field while the
connection keeps working, metrics, fragmented and text frames, quick policies on the loop and models on a worker,
and the same answers as the uvicorn route."""

from __future__ import annotations

import socket

import numpy as np
import pytest
import websockets.sync.client
from fastapi.testclient import TestClient
from openpi_client import msgpack_numpy
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.exceptions import ConnectionClosed, InvalidStatus

from services.inference.app import create_app
from services.inference.host import QUICK_CALLS, PolicyHost
from services.inference.policy import LocalModelPolicy
from services.inference.ws_server import OpenpiServer
from tests.conftest import eventually
from tests.inference.helpers import CAMS, ScriptedExpert, StepClock, ThreadRecorder, make_obs, openpi_dict

KEY = "s3cret"
HANDSHAKE = (b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
             b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")


@pytest.fixture(scope="module")
def model():
    return LocalModelPolicy.fresh("test-tiny", seed=0, device="cpu")


@pytest.fixture()
def served(model):
    """A model behind the server, with an API key; yields (server, host)."""
    host = PolicyHost(model)
    with OpenpiServer(host, "127.0.0.1", 0, api_key=KEY) as server:
        yield server, host


def connect(url: str, key: str | None = KEY):
    headers = {"Authorization": f"Api-Key {key}"} if key else None
    return websockets.sync.client.connect(url, compression=None, max_size=None, additional_headers=headers)


def test_handshake_without_the_key_is_refused_with_403_naming_the_header(served):
    server, _ = served
    for key in (None, "wrong"):
        with pytest.raises(InvalidStatus) as refused:
            WebsocketClientPolicy(server.url, api_key=key)
        assert refused.value.response.status_code == 403
        assert b"authorization" in refused.value.response.body
    with pytest.raises(InvalidStatus) as other_path:
        connect(server.url + "/elsewhere")
    assert other_path.value.response.status_code == 404
    bearer = websockets.sync.client.connect(server.url + "/ws", additional_headers={"Authorization": f"Bearer {KEY}"})
    with bearer:
        assert msgpack_numpy.unpackb(bearer.recv())["policy_id"] == "test-tiny-init-seed0"


def test_metadata_a_chunk_and_bad_observations_the_client_raises(served, model):
    server, host = served
    client = WebsocketClientPolicy(server.url, api_key=KEY)
    md = client.get_server_metadata()
    assert md["policy_id"] == "test-tiny-init-seed0" and md["trained"] is False and md["cameras"] == list(CAMS)
    obs = make_obs(seed=2, seq=17, step=4)
    out = client.infer(openpi_dict(obs))
    assert out["actions"].shape == (50, 24) and out["actions"].dtype == np.float32
    np.testing.assert_array_equal(out["actions"], model.infer(obs).actions)
    assert out["obs_seq"] == 17 and out["obs_stamp_ns"] == obs.header.stamp_ns and "infer_ms" in out["server_timing"]
    for change, field in ((lambda d: d["images"].pop("wrist_left"), "images.wrist_left"),  # the policy's check
                          (lambda d: d.update(state=np.zeros(7, np.float32)), "state"),  # the schema's
                          (lambda d: d.update(typo=1), "typo")):
        bad = openpi_dict(obs)
        change(bad)
        with pytest.raises(RuntimeError, match=f"bad observation: {field}"):
            client.infer(bad)
    again = client.infer(openpi_dict(obs))  # the connection still serves
    np.testing.assert_array_equal(again["actions"], out["actions"])
    assert again["server_timing"]["prev_total_ms"] > 0
    want = ('ew2d_inference_requests_total{outcome="bad_input",transport="websocket"} 3.0',
            'ew2d_inference_requests_total{outcome="ok",transport="websocket"} 2.0',
            'ew2d_inference_request_seconds_count{transport="websocket"} 2.0',
            'ew2d_inference_infer_seconds_count{transport="websocket"} 2.0')
    # recorded just after each reply is sent, so possibly a moment after the client has it
    eventually(lambda: all(w in host.metrics.render().decode() for w in want), 5, "the websocket metrics")


def test_fragmented_and_text_frames(served):
    server, host = served
    frame = msgpack_numpy.packb(openpi_dict(make_obs(seq=5)))
    with connect(server.url) as ws:
        ws.recv()
        ws.send([frame[:1000], frame[1000:5000], frame[5000:]])  # one message in three frames
        assert msgpack_numpy.unpackb(ws.recv())["obs_seq"] == 5
        ws.send("hello")
        assert ws.recv() == "bad observation: frames must be binary msgpack maps"
        ws.send(b"\xc1 not msgpack")
        assert ws.recv().startswith("bad observation: payload")
        ws.send(frame)
        assert msgpack_numpy.unpackb(ws.recv())["obs_seq"] == 5


@pytest.mark.parametrize("call_s, inline", [(1e-5, True), (5e-3, False)])
def test_quick_policies_answer_on_the_loop_models_on_a_worker(call_s, inline):
    policy = ThreadRecorder()
    host = PolicyHost(policy, clock=StepClock(call_s))  # every call measures call_s
    with OpenpiServer(host, "127.0.0.1", 0) as server:
        client = WebsocketClientPolicy(server.url)
        for i in range(QUICK_CALLS + 4):
            assert client.infer(openpi_dict(make_obs(seq=i)))["obs_seq"] == i
    on_loop = [name == "openpi-ws" for name in policy.threads]
    assert not any(on_loop[:QUICK_CALLS])  # not known to be quick yet: on a worker thread, as a slow policy
    assert host.quick is inline and on_loop[QUICK_CALLS:] == [inline] * 4


def test_same_reply_as_the_uvicorn_route():
    host = PolicyHost(ScriptedExpert())
    frame = msgpack_numpy.packb(openpi_dict(make_obs(seed=3, seq=8)))
    with OpenpiServer(host, "127.0.0.1", 0) as server, connect(server.url, None) as ws:
        hello = ws.recv()
        ws.send(frame)
        dedicated = msgpack_numpy.unpackb(ws.recv())
    with TestClient(create_app(host)) as c, c.websocket_connect("/ws") as route:
        assert msgpack_numpy.unpackb(route.receive_bytes()) == msgpack_numpy.unpackb(hello)
        route.send_bytes(frame)
        via_route = msgpack_numpy.unpackb(route.receive_bytes())
    for reply in (dedicated, via_route):
        reply.pop("server_timing")
    np.testing.assert_array_equal(dedicated.pop("actions"), via_route.pop("actions"))
    assert dedicated == via_route


def test_leaving_closes_connections_going_away():
    with OpenpiServer(PolicyHost(ScriptedExpert()), "127.0.0.1", 0) as server, connect(server.url, None) as ws:
        ws.recv()
        server.close()  # what leaving the with block does
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=5)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1001


def test_keepalive_pings_close_silent_peers_and_keep_live_clients():
    host = PolicyHost(ScriptedExpert())
    with OpenpiServer(host, "127.0.0.1", 0, open_timeout_s=0.2, ping_interval_s=0.1) as server:
        port = int(server.url.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port)) as silent:  # never sends its handshake
            silent.settimeout(5)
            assert silent.recv(100) == b""  # closed by the server
        client = WebsocketClientPolicy(server.url)  # its library answers pings on its own
        eventually(lambda: server.pings_sent >= 5, 5, "five keepalive pings")
        assert client.infer(openpi_dict(make_obs(seq=3)))["obs_seq"] == 3  # still connected
        with socket.create_connection(("127.0.0.1", port)) as deaf:  # a handshake, then it never answers a ping
            deaf.sendall(HANDSHAKE)
            deaf.settimeout(5)
            got = b""
            while chunk := deaf.recv(1 << 16):  # the 101, the metadata, a ping, then the close
                got += chunk
            assert got.startswith(b"HTTP/1.1 101") and b"keepalive ping timeout" in got


def test_a_busy_port_names_the_address():
    with OpenpiServer(PolicyHost(ScriptedExpert()), "127.0.0.1", 0) as server:
        port = int(server.url.rsplit(":", 1)[1])
        with pytest.raises(OSError, match=f"127.0.0.1:{port}"):
            OpenpiServer(PolicyHost(ScriptedExpert()), "127.0.0.1", port)
