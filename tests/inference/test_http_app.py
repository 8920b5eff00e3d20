"""The FastAPI app in-process: /v1/act in msgpack and JSON, bad inputs -> 4xx naming the field, auth, metrics,
checkpoint swap, and the openpi websocket protocol (metadata first, errors as text, connection survives)."""

from __future__ import annotations

import json

import msgpack
import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from openpi_client import msgpack_numpy

from services.inference.app import create_app
from services.inference.host import QUICK_CALLS, PolicyHost
from services.inference.policy import LocalModelPolicy
from shared import codec
from shared.messages import ActionChunk
from tests.inference.helpers import ScriptedExpert, StepClock, ThreadRecorder, make_obs, openpi_dict
from training.policy import save_checkpoint

MP = {"content-type": "application/msgpack"}


@pytest.fixture(scope="module")
def model_policy():
    return LocalModelPolicy.fresh("cpu-small", seed=0, device="cpu")


@pytest.fixture()
def client(model_policy):
    host = PolicyHost(model_policy, loader=lambda p: LocalModelPolicy.from_checkpoint(p, device="cpu", seed=0))
    with TestClient(create_app(host)) as c:
        yield c


def test_msgpack_and_json_give_the_same_chunk(client, model_policy):
    obs = make_obs(seed=3, seq=11)
    r = client.post("/v1/act", content=codec.encode(obs, image_format="png"), headers=MP)
    assert r.status_code == 200 and r.headers["content-type"] == "application/msgpack"
    chunk = codec.decode(r.content, ActionChunk)
    assert chunk.obs_seq == 11 and chunk.obs_stamp_ns == obs.header.stamp_ns and chunk.actions.shape == (50, 24)
    r2 = client.post("/v1/act", content=obs.model_dump_json(by_alias=True),
                     headers={"content-type": "application/json"})
    assert r2.status_code == 200, r2.text
    chunk2 = ActionChunk.model_validate_json(r2.content)
    np.testing.assert_array_equal(chunk.actions, chunk2.actions)
    np.testing.assert_array_equal(chunk.actions, model_policy.infer(obs).actions)  # = calling the model directly


@pytest.mark.parametrize("obs_kw, field", [
    (dict(cams=("top", "wrist_left")), "images.wrist_right"),
    (dict(hw=(480, 640)), "images.top"),
])
def test_bad_images_get_422_naming_the_camera(client, obs_kw, field):
    r = client.post("/v1/act", content=codec.encode(make_obs(**obs_kw), image_format="raw"), headers=MP)
    assert r.status_code == 422 and r.json()["detail"].startswith(field)


def _wire_with(**changes) -> bytes:
    d = codec.to_wire(make_obs(), image_format="raw")
    d.update(changes)
    return msgpack.packb(d, default=codec._default, use_bin_type=True)


@pytest.mark.parametrize("payload, field", [
    (lambda: _wire_with(q=np.zeros(23, np.float32)), "q"),
    (lambda: _wire_with(q=np.full(24, np.nan, np.float32)), "q"),
    (lambda: b"\xc1garbage", "payload"),
    (lambda: _wire_with(header={"schema": {"name": "ew2d.ActionChunk", "version": 1}, "seq": 0, "stamp_ns": 0}),
     "header.schema.name"),
])
def test_bad_payloads_get_422_naming_the_field(client, payload, field):
    r = client.post("/v1/act", content=payload(), headers=MP)
    assert r.status_code == 422 and r.json()["detail"].startswith(field), r.text
    assert client.post("/v1/act", content=codec.encode(make_obs()), headers=MP).status_code == 200  # still serving


def test_bad_json_and_content_type(client):
    d = json.loads(make_obs().model_dump_json(by_alias=True))
    d["q"] = d["q"][:5]
    r = client.post("/v1/act", json=d)
    assert r.status_code == 422 and r.json()["detail"].startswith("q")
    assert client.post("/v1/act", content=b"x", headers={"content-type": "text/plain"}).status_code == 415


def test_metadata_health_metrics(client):
    md = client.get("/v1/metadata").json()
    assert md["trained"] is False and md["horizon"] == 50 and md["cameras"] == ["top", "wrist_left", "wrist_right"]
    assert client.get("/healthz").json()["status"] == "ok"
    client.post("/v1/act", content=codec.encode(make_obs()), headers=MP)
    text = client.get("/metrics").text
    assert 'ew2d_inference_infer_seconds_bucket{le="0.05",transport="http"}' in text
    assert 'ew2d_inference_request_seconds_count{transport="http"}' in text
    assert "ew2d_inference_obs_to_chunk_seconds" in text


def test_checkpoint_swap_without_restart(model_policy, tmp_path):
    import torch

    torch.manual_seed(99)
    from training.policy import PolicyModel, get_config

    host = PolicyHost(model_policy, loader=lambda p: LocalModelPolicy.from_checkpoint(p, device="cpu", seed=0))
    client = TestClient(create_app(host, api_key="k", checkpoint_root=tmp_path), headers={"authorization": "Api-Key k"})
    other = PolicyModel(get_config("cpu-small"))
    path = save_checkpoint(tmp_path / "new.safetensors", other, extra={"policy_id": "new-one"})
    obs = codec.encode(make_obs(seed=4))
    before = codec.decode(client.post("/v1/act", content=obs, headers=MP).content, ActionChunk)
    r = client.post("/v1/checkpoint", json={"path": str(path)})
    assert r.status_code == 200 and r.json()["policy_id"] == "new-one" and r.json()["trained"] is True
    after = codec.decode(client.post("/v1/act", content=obs, headers=MP).content, ActionChunk)
    assert after.policy_id == "new-one" and not np.array_equal(before.actions, after.actions)
    bad = client.post("/v1/checkpoint", json={"path": str(tmp_path / "nope.safetensors")})
    assert bad.status_code == 400 and bad.json()["detail"].startswith("path")
    assert client.get("/v1/metadata").json()["policy_id"] == "new-one"  # a failed swap keeps the current one


def test_the_control_plane_is_off_without_a_key_and_swaps_stay_under_the_root(client, tmp_path):
    """No key: anyone reaching the server could swap the policy that drives the robot, so checkpoint and reset are
    off. With a key: a path outside the root is refused the same whether or not it exists (no probing)."""
    for route, body in (("/v1/checkpoint", {"path": "/etc/passwd"}), ("/v1/reset", None)):
        r = client.post(route, json=body)
        assert r.status_code == 403 and "--api-key" in r.json()["detail"]
    host = PolicyHost(ScriptedExpert())
    (tmp_path / "root").mkdir()
    auth = {"authorization": "Api-Key k"}
    with TestClient(create_app(host, api_key="k", checkpoint_root=tmp_path / "root")) as c:
        assert c.post("/v1/checkpoint", json={"path": "/etc/passwd"}).status_code == 401  # no key sent
        exists = c.post("/v1/checkpoint", json={"path": "/etc/passwd"}, headers=auth)
        missing = c.post("/v1/checkpoint", json={"path": "/etc/no-such-file"}, headers=auth)
        escape = c.post("/v1/checkpoint", json={"path": str(tmp_path / "root" / ".." / "x.safetensors")}, headers=auth)
        for r in (exists, missing, escape):
            assert r.status_code == 403 and r.json()["detail"].startswith("path: outside the allowed checkpoint root")
        assert exists.json()["detail"].replace("passwd", "") == missing.json()["detail"].replace("no-such-file", "")
        assert c.post("/v1/reset", headers=auth).status_code == 200
    with TestClient(create_app(host, api_key="k")) as c:  # a key but no root: no swaps
        r = c.post("/v1/checkpoint", json={"path": str(tmp_path / "x")}, headers=auth)
        assert r.status_code == 403 and "no checkpoint root" in r.json()["detail"]


def test_a_body_over_the_limit_is_refused_before_it_is_read():
    host = PolicyHost(ScriptedExpert())
    with TestClient(create_app(host, max_body_bytes=1 << 20)) as c:
        r = c.post("/v1/act", content=b"x" * ((1 << 20) + 1), headers=MP)
        assert r.status_code == 413 and r.json()["detail"].startswith("body: ")

        def chunked():  # no Content-Length: refused while it streams
            for _ in range(40):
                yield b"y" * 65536

        r = c.post("/v1/act", content=chunked(), headers=MP)
        assert r.status_code == 413 and "limit" in r.json()["detail"]


def test_api_key_required_when_configured():
    host = PolicyHost(ScriptedExpert())
    with TestClient(create_app(host, api_key="s3cret")) as c:
        assert c.get("/v1/metadata").status_code == 401
        assert c.get("/v1/metadata", headers={"authorization": "Api-Key wrong"}).status_code == 401
        assert c.get("/v1/metadata", headers={"authorization": "Api-Key s3cret"}).status_code == 200
        assert c.get("/v1/metadata", headers={"authorization": "Bearer s3cret"}).status_code == 200
        assert c.get("/healthz").status_code == 200
        with pytest.raises(WebSocketDisconnect) as refused, c.websocket_connect("/"):
            pass
        assert refused.value.code == 1008
        with c.websocket_connect("/ws", headers={"authorization": "Api-Key s3cret"}) as ws:
            assert msgpack_numpy.unpackb(ws.receive_bytes())["policy_id"] == "scripted-hold"


def test_healthz_reports_the_bus_state():
    state = ["connecting"]
    with TestClient(create_app(PolicyHost(ScriptedExpert()), bus_state=lambda: state[0])) as c:
        assert c.get("/healthz").json()["bus"] == "connecting"
        state[0] = "connected"
        assert c.get("/healthz").json() == {"status": "ok", "policy_id": "scripted-hold", "trained": False,
                                            "bus": "connected"}
    with TestClient(create_app(PolicyHost(ScriptedExpert()))) as c:
        assert c.get("/healthz").json()["bus"] == "disabled"


@pytest.mark.parametrize("call_s, inline", [(1e-5, True), (5e-3, False)])
def test_quick_policies_are_called_on_the_event_loop_others_on_a_worker(call_s, inline):
    policy = ThreadRecorder()
    host = PolicyHost(policy, clock=StepClock(call_s))  # every call measures call_s
    with TestClient(create_app(host)) as c, c.websocket_connect("/") as ws:
        ws.receive_bytes()
        for i in range(QUICK_CALLS + 4):
            ws.send_bytes(msgpack_numpy.packb(openpi_dict(make_obs(seq=i))))
            assert msgpack_numpy.unpackb(ws.receive_bytes())["obs_seq"] == i
        r = c.post("/v1/act", content=codec.encode(make_obs(seq=99)), headers=MP)
        assert r.status_code == 200 and codec.decode(r.content, ActionChunk).obs_seq == 99
    on_worker = [name == "AnyIO worker thread" for name in policy.threads]
    assert all(on_worker[:QUICK_CALLS])  # not known to be quick yet: on a worker thread, as a slow policy
    assert host.quick is inline and on_worker[QUICK_CALLS:] == [not inline] * 5
    host.swap(ScriptedExpert())
    assert not host.quick  # a new policy is timed afresh


def test_websocket_keeps_compressed_images_compressed():
    compressed: list[bool] = []

    class Looker(ScriptedExpert):
        def infer(self, obs):
            compressed.extend(obs.images.encoded(c) is not None for c in obs.images)
            return super().infer(obs)

    obs = make_obs(seq=4)
    as_maps = {c: codec.encode_image(obs.images[c], "jpeg") for c in obs.images}  # shared.codec's image map
    as_files = {c: m[b"data"] for c, m in as_maps.items()}  # the JPEG files' bytes
    with TestClient(create_app(PolicyHost(Looker()))) as c, c.websocket_connect("/") as ws:
        ws.receive_bytes()
        for images in (as_maps, as_files):
            ws.send_bytes(msgpack_numpy.packb({**openpi_dict(obs), "images": images}))
            assert msgpack_numpy.unpackb(ws.receive_bytes())["obs_seq"] == 4
    assert compressed == [True] * 6


def test_websocket_protocol_in_process():
    expert = ScriptedExpert()
    with TestClient(create_app(PolicyHost(expert))) as c, c.websocket_connect("/") as ws:
        assert msgpack_numpy.unpackb(ws.receive_bytes())["policy_id"] == "scripted-hold"
        obs = make_obs(seq=3)
        ws.send_bytes(msgpack_numpy.packb(openpi_dict(obs)))
        out = msgpack_numpy.unpackb(ws.receive_bytes())
        assert out["actions"].shape == (50, 24) and out["actions"].dtype == np.float32
        assert out["obs_seq"] == 3 and "infer_ms" in out["server_timing"]
        bad = openpi_dict(obs)
        bad["state"] = np.zeros(7)
        ws.send_bytes(msgpack_numpy.packb(bad))
        assert ws.receive_text().startswith("bad observation: state")
        ws.send_bytes(msgpack_numpy.packb({**openpi_dict(obs), "typo": 1}))
        assert "typo" in ws.receive_text()
        ws.send_bytes(msgpack_numpy.packb(openpi_dict(obs)))  # still answering after the errors
        out = msgpack_numpy.unpackb(ws.receive_bytes())
        assert "prev_total_ms" in out["server_timing"] and expert.calls == 2
