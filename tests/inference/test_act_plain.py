"""POST /v1/act with a plain body (the websocket's keys) in JSON or msgpack, images as arrays, nested lists or
base64 JPEG/PNG; the full Observation still accepted; every malformed field a 422 naming it."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from openpi_client import msgpack_numpy

from services.inference.app import create_app
from services.inference.host import PolicyHost
from services.inference.policy import LocalModelPolicy
from shared import codec
from shared.messages import ActionChunk
from tests.inference.helpers import ScriptedExpert, make_obs, openpi_dict, plain_json

MP = {"content-type": "application/msgpack"}


@pytest.fixture(scope="module")
def model_policy():
    return LocalModelPolicy.fresh("test-tiny", seed=0, device="cpu")


@pytest.fixture(scope="module")
def client(model_policy):
    with TestClient(create_app(PolicyHost(model_policy))) as c:
        yield c


def chunk_of(r) -> ActionChunk:
    assert r.status_code == 200, r.text
    if r.headers["content-type"] == "application/msgpack":
        return codec.decode(r.content, ActionChunk)
    return ActionChunk.model_validate_json(r.content)


def test_plain_json_and_msgpack_give_the_chunk_of_the_full_observation(client, model_policy):
    obs = make_obs(seed=5, seq=12, step=3)
    full = chunk_of(client.post("/v1/act", content=codec.encode(obs, image_format="raw"), headers=MP))
    as_json = chunk_of(client.post("/v1/act", json=plain_json(obs)))
    as_msgpack = chunk_of(client.post("/v1/act", content=msgpack_numpy.packb(openpi_dict(obs)), headers=MP))
    for chunk in (as_json, as_msgpack):
        np.testing.assert_array_equal(chunk.actions, full.actions)
        assert chunk.obs_seq == 12 and chunk.obs_stamp_ns == obs.header.stamp_ns and chunk.robot_id == "r1"
    np.testing.assert_array_equal(full.actions, model_policy.infer(obs).actions)


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_base64_images_decode_like_the_codec(client, fmt):
    obs = make_obs(seed=6, seq=2)
    full = chunk_of(client.post("/v1/act", content=codec.encode(obs, image_format=fmt), headers=MP))
    body = plain_json(obs, f"base64-{fmt}")
    np.testing.assert_array_equal(chunk_of(client.post("/v1/act", json=body)).actions, full.actions)
    body["images"]["top"] = f"data:image/{fmt};base64," + body["images"]["top"]  # a data URL works too
    np.testing.assert_array_equal(chunk_of(client.post("/v1/act", json=body)).actions, full.actions)


def test_minimal_body_defaults_and_msgpack_answer_on_accept():
    expert = ScriptedExpert()
    obs = make_obs(seq=0)
    with TestClient(create_app(PolicyHost(expert))) as c:
        body = {"state": obs.q.tolist(), "images": plain_json(obs, "base64-jpeg")["images"]}
        r = c.post("/v1/act", json=body, headers={"accept": "application/msgpack"})
        chunk = chunk_of(r)
    assert r.headers["content-type"] == "application/msgpack" and chunk.robot_id == "openpi"
    np.testing.assert_allclose(chunk.actions[0], obs.q)  # the scripted expert holds the state it was sent


def _json_with(**changes) -> dict:
    d = plain_json(make_obs(hw=(240, 320)), "base64-jpeg")
    for k, v in changes.items():
        if v is KeyError:
            d.pop(k)
        else:
            d[k] = v
    return d


def _images_with(**cams) -> dict:
    images = _json_with()["images"]
    images.update(cams)
    return {k: v for k, v in images.items() if v is not KeyError}


TINY_PNG = base64.b64encode(codec.encode_image(np.zeros((24, 32, 3), np.uint8), "png")[b"data"]).decode()
BAD_JSON = [
    (_json_with(state=KeyError), "state: Field required"),
    (_json_with(images=KeyError), "images: Field required"),
    (_json_with(state=[0.0] * 23), "state:"),
    (_json_with(state="zeros"), "state:"),
    (_json_with(dq=[0.0] * 25), "dq:"),
    (_json_with(images=[1, 2, 3]), "images:"),
    (_json_with(images=_images_with(top="not base64!")), "images.top: not a JPEG/PNG"),
    (_json_with(images=_images_with(top=base64.b64encode(b"GIF89a....").decode())), "images.top: not a JPEG/PNG"),
    (_json_with(images=_images_with(top=[[0, 1, 2]])), "images.top:"),
    (_json_with(images=_images_with(top=[[[0.5, 1.0, 2.0]]])), "images.top:"),
    (_json_with(images=_images_with(top=[[[0, 1, 300]]])), "images.top:"),
    (_json_with(images=_images_with(top=TINY_PNG)), "images.top: image must be 240x320x3"),
    (_json_with(images=_images_with(wrist_right=KeyError)), "images.wrist_right: missing camera"),
    (_json_with(typo=1), "typo: unknown observation key"),
    (_json_with(prompt=7), "prompt:"),
    (_json_with(step=-1), "step:"),
    (_json_with(robot_id="no spaces allowed"), "robot_id:"),
    (_json_with(seq=-1), "seq:"),
    ([1, 2], "observation: must be a map"),
]


@pytest.mark.parametrize("body, detail", BAD_JSON, ids=[d for _, d in BAD_JSON])
def test_bad_json_fields_get_422_naming_them(client, body, detail):
    r = client.post("/v1/act", json=body)
    assert r.status_code == 422 and r.json()["detail"].startswith(detail), r.text


def _msgpack_with(**changes) -> bytes:
    d = openpi_dict(make_obs())
    d.update(changes)
    return msgpack_numpy.packb(d)


@pytest.mark.parametrize("body, detail", [
    (lambda: _msgpack_with(state=np.full(24, np.nan, np.float32)), "state:"),
    (lambda: _msgpack_with(state=np.zeros(7, np.float32)), "state:"),
    (lambda: _msgpack_with(images={"top": np.zeros((240, 320), np.uint8)}), "images.top:"),
    (lambda: _msgpack_with(images={**openpi_dict(make_obs())["images"], "top": b"\x00not an image"}),
     "images.top: not a JPEG/PNG"),
    (lambda: b"\xc1garbage", "payload"),
    (lambda: b"{not json", "payload: not valid JSON"),
])
def test_bad_msgpack_and_malformed_bodies_get_422(client, body, detail):
    ctype = "application/json" if detail.startswith("payload: not valid JSON") else MP["content-type"]
    r = client.post("/v1/act", content=body(), headers={"content-type": ctype})
    assert r.status_code == 422 and r.json()["detail"].startswith(detail), r.text


def test_bad_input_is_counted_and_the_server_keeps_serving(client):
    client.post("/v1/act", json={"images": {}})
    text = client.get("/metrics").text
    assert 'ew2d_inference_requests_total{outcome="bad_input",transport="http"}' in text
    assert client.post("/v1/act", json=plain_json(make_obs(), "base64-png")).status_code == 200


def test_float64_state_and_file_bytes_images_take_the_validating_path(client, model_policy):
    obs = make_obs(seed=9)
    d = openpi_dict(obs)
    want = model_policy.infer(obs).actions
    d64 = {**d, "state": d["state"].astype(np.float64), "last_command": d["last_command"].astype(np.float64)}
    np.testing.assert_array_equal(chunk_of(client.post("/v1/act", content=msgpack_numpy.packb(d64), headers=MP))
                                  .actions, want)
    png = {c: codec.encode_image(obs.images[c], "png")[b"data"] for c in obs.images}  # lossless: same pixels
    r = client.post("/v1/act", content=msgpack_numpy.packb({**d, "images": png}), headers=MP)
    np.testing.assert_array_equal(chunk_of(r).actions, want)
    assert json.loads(json.dumps(plain_json(obs)))["state"] == obs.q.tolist()
