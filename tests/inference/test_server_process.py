"""The real server as an OS process: zenoh through a `python -m shared.bus` router, uvicorn on 127.0.0.1, the openpi
websocket on its own port, and openpi_client.WebsocketClientPolicy unmodified. The transports answer the same
observation identically."""

from __future__ import annotations

import signal
import threading

import httpx
import numpy as np
import pytest
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from shared import codec
from shared.bus import BusSettings, Publisher, Subscriber, alive_services, open_session
from shared.keys import Keys
from shared.messages import ActionChunk, Observation
from tests.conftest import eventually, free_port, router_env, spawn, stop, wait_line
from tests.inference.helpers import make_obs, openpi_dict

KEY = "k3y"
AUTH = {"authorization": f"Api-Key {KEY}"}
MP = {"content-type": "application/msgpack", **AUTH}


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    zport = free_port()
    router = spawn("shared.bus", "--listen", f"tcp/127.0.0.1:{zport}")
    wait_line(router, "READY")
    env = {**router_env(zport), "EW2D_KEY_PREFIX": "ew2d"}
    hport, wsport = free_port(), free_port()
    ckpt = tmp_path_factory.mktemp("ckpt")
    server = spawn("services.inference", "--port", str(hport), "--ws-port", str(wsport), "--api-key", KEY,
                   "--instance", "inf-test", "--checkpoint", "none", "--checkpoint-root", str(ckpt), env=env)
    try:
        line = wait_line(server, "READY")
        assert line.split() == ["READY", f"http://127.0.0.1:{hport}", f"ws://127.0.0.1:{wsport}"]
        with pytest.MonkeyPatch.context() as mp:  # this process's own sessions read the env; restored after
            for k, v in env.items():
                mp.setenv(k, v)
            with open_session(BusSettings()) as session:
                yield {"session": session, "url": f"http://127.0.0.1:{hport}", "port": hport, "env": env,
                       "ws": f"ws://127.0.0.1:{wsport}",
                       "server": server, "tmp": ckpt}
    finally:
        stop(server)
        stop(router)


def zenoh_chunk(session, obs, timeout=20.0, keys=Keys()) -> ActionChunk:
    """Publish ``obs`` (raw images) until a chunk answering its seq arrives."""
    got, done = [], threading.Event()

    def on_chunk(msg, key):
        if msg.obs_seq == obs.header.seq:
            got.append(msg)
            done.set()

    sub = Subscriber(session, keys.robot_chunk(obs.robot_id), ActionChunk, on_chunk)
    pub = Publisher(session, keys.robot_obs(obs.robot_id), type(obs), image_format="raw")
    eventually(lambda: pub.put(obs) and done.wait(0.5), timeout, f"a chunk for {obs.robot_id} seq {obs.header.seq}")
    sub.close()
    pub.close()
    assert got, f"no chunk for {obs.robot_id} seq {obs.header.seq}"
    return got[0]


def test_three_transports_return_the_same_chunk(stack):
    obs = make_obs(seed=7, robot_id="tri", seq=41, step=5)
    r = httpx.post(stack["url"] + "/v1/act", content=codec.encode(obs, image_format="raw"), headers=MP, timeout=30)
    assert r.status_code == 200, r.text
    via_http = codec.decode(r.content, ActionChunk)
    via_zenoh = zenoh_chunk(stack["session"], obs)
    client = WebsocketClientPolicy(stack["ws"], api_key=KEY)  # the dedicated port
    assert client.get_server_metadata()["trained"] is False
    via_ws = client.infer(openpi_dict(obs))
    assert via_ws["actions"].shape == (50, 24) and via_ws["actions"].dtype == np.float32
    route = WebsocketClientPolicy("127.0.0.1", stack["port"], api_key=KEY)  # the HTTP port's route
    np.testing.assert_array_equal(via_http.actions, via_zenoh.actions)
    np.testing.assert_array_equal(via_http.actions, via_ws["actions"])
    np.testing.assert_array_equal(via_http.actions, route.infer(openpi_dict(obs))["actions"])
    assert via_zenoh.obs_seq == 41 and via_zenoh.obs_stamp_ns == obs.header.stamp_ns
    # and the same as the model called directly in this process (same seed, same config)
    from services.inference.policy import LocalModelPolicy

    direct = LocalModelPolicy.fresh("cpu-small", seed=0, device="cpu").infer(obs).actions
    np.testing.assert_allclose(direct, via_http.actions, atol=1e-5)
    # a bad observation gets an error text; the client raises and the connection keeps working
    bad = openpi_dict(obs)
    del bad["images"]["wrist_left"]
    with pytest.raises(RuntimeError, match="images.wrist_left"):
        client.infer(bad)
    np.testing.assert_array_equal(client.infer(openpi_dict(obs))["actions"], via_http.actions)


def test_remote_policy_plugs_into_another_host(stack):
    """HttpPolicy is a Policy: a second host (a proxy) serves the remote model; bad input stays a clear error."""
    from services.inference.client import HttpPolicy
    from services.inference.host import PolicyHost
    from services.inference.policy import ObservationError

    obs = make_obs(seed=8, robot_id="proxy", seq=2)
    with HttpPolicy(stack["url"], api_key=KEY, image_format="raw") as remote:
        assert remote.metadata["policy_id"] and remote.metadata["remote"] == stack["url"]
        proxy = PolicyHost(remote)
        chunk, _ = proxy.act(obs, "proxy")
        direct = httpx.post(stack["url"] + "/v1/act", content=codec.encode(obs, image_format="raw"), headers=MP)
        np.testing.assert_array_equal(chunk.actions, codec.decode(direct.content, ActionChunk).actions)
        with pytest.raises(ObservationError) as e:
            remote.infer(make_obs(cams=("top",)))
        assert e.value.field == "images.wrist_left"
        remote.reset()


def test_auth_is_enforced_on_http_and_websocket(stack):
    assert httpx.get(stack["url"] + "/v1/metadata").status_code == 401
    assert httpx.get(stack["url"] + "/healthz").json()["status"] == "ok"
    for url in (stack["ws"], stack["url"].replace("http", "ws")):  # the dedicated port and the HTTP port's route
        with pytest.raises(Exception, match="403"):
            WebsocketClientPolicy(url, api_key="wrong")


def test_zenoh_serves_several_robots_and_survives_bad_messages(stack):
    session, keys = stack["session"], Keys()
    counts: dict[str, list[int]] = {"a": [], "b": []}
    subs = [Subscriber(session, keys.robot_chunk(r), ActionChunk, lambda m, k, r=r: counts[r].append(m.obs_seq))
            for r in counts]
    pubs = {r: Publisher(session, keys.robot_obs(r), Observation, image_format="jpeg")
            for r in ("a", "b", "bad_img")}
    seq = 0

    def publish_until_both_served():  # a 30 Hz stream per robot, plus bad images and garbage, until chunks flow
        nonlocal seq
        seq += 1
        for r in ("a", "b"):
            pubs[r].put(make_obs(seed=seq % 3, robot_id=r, seq=seq, step=seq))
        pubs["bad_img"].put(make_obs(robot_id="bad_img", seq=seq, hw=(120, 160)))
        session.put(keys.robot_obs("garbage"), b"\x00not msgpack")
        return len(counts["a"]) >= 3 and len(counts["b"]) >= 3

    eventually(publish_until_both_served, 60, "3 chunks for each of robots a and b", interval=1 / 30)
    for s in subs:
        s.close()
    for p in pubs.values():
        p.close()
    assert len(counts["a"]) >= 3 and len(counts["b"]) >= 3, counts
    assert all(0 < s <= seq for s in counts["a"] + counts["b"])
    assert counts["a"] == sorted(counts["a"])  # latest-only: never answers an older observation after a newer
    def metrics_with_bad_input() -> str | None:
        text = httpx.get(stack["url"] + "/metrics").text
        return text if 'ew2d_inference_requests_total{outcome="bad_input",transport="zenoh"}' in text else None

    text = eventually(metrics_with_bad_input, 10, "the bad image counted as bad input")
    assert 'ew2d_inference_obs_to_chunk_seconds_count{transport="zenoh"}' in text
    rejected = [ln for ln in text.splitlines() if ln.startswith("ew2d_inference_zenoh_rejected ")]
    assert rejected and float(rejected[0].split()[1]) >= 1  # the garbage payloads, dropped and counted
    assert ("inference", "inf-test") in alive_services(session, keys, timeout=2.0)


def test_checkpoint_swap_in_the_running_server(stack):
    import torch

    from training.policy import PolicyModel, get_config, save_checkpoint

    torch.manual_seed(123)
    path = save_checkpoint(stack["tmp"] / "swap.safetensors", PolicyModel(get_config("cpu-small")),
                           extra={"policy_id": "swapped"})
    r = httpx.post(stack["url"] + "/v1/checkpoint", json={"path": str(path)}, headers=AUTH, timeout=60)
    assert r.status_code == 200 and r.json()["policy_id"] == "swapped"
    chunk = zenoh_chunk(stack["session"], make_obs(robot_id="after_swap", seq=3))
    assert chunk.policy_id == "swapped"


def test_zenoh_only_server_loads_a_checkpoint_every_k_cadence_and_stops_on_sigterm(stack):
    import torch

    from training.policy import PolicyModel, get_config, save_checkpoint

    torch.manual_seed(5)
    path = save_checkpoint(stack["tmp"] / "boot.safetensors", PolicyModel(get_config("cpu-small")),
                           extra={"policy_id": "boot"})
    keys = Keys("ew2dz")  # its own prefix: the other server does not answer these robots
    proc = spawn("services.inference", "--no-http", "--checkpoint", str(path), "--instance", "inf-z",
                 "--cadence", "every_k", "--every-k", "5", env={**stack["env"], "EW2D_KEY_PREFIX": keys.prefix})
    session = stack["session"]
    try:
        wait_line(proc, "READY")
        chunk = zenoh_chunk(session, make_obs(robot_id="zonly", seq=1000, step=1000), timeout=30, keys=keys)
        assert chunk.policy_id == "boot"
        steps: list[int] = []
        sub = Subscriber(session, keys.robot_chunk("zonly"), ActionChunk, lambda m, k: steps.append(m.obs_seq))
        with Publisher(session, keys.robot_obs("zonly"), Observation) as pub:
            step = iter(range(10**6))  # steps restart at 0: a reset, served at once, then every >= 5 steps

            def publish_next():
                i = next(step)
                pub.put(make_obs(robot_id="zonly", seq=i, step=i))
                return len(steps) >= 3

            eventually(publish_next, 60, "3 chunks at the every-5-steps cadence", interval=1 / 30)
        sub.close()
        assert len(steps) >= 3 and steps[0] < 5, steps
        assert all(b - a >= 5 for a, b in zip(steps, steps[1:])), steps
        eventually(lambda: ("inference", "inf-z") in alive_services(session, keys, 1.0), 10, "token inference/inf-z")
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(15)
    assert rc == 0
    eventually(lambda: ("inference", "inf-z") not in alive_services(session, keys, 1.0), 10, "token withdrawn")


def test_full_server_stops_cleanly_on_sigterm(stack):  # keep last: it stops the module's server
    server = stack["server"]
    assert ("inference", "inf-test") in alive_services(stack["session"], Keys(), timeout=2.0)
    server.send_signal(signal.SIGTERM)
    assert server.wait(15) == 0
    eventually(lambda: ("inference", "inf-test") not in alive_services(stack["session"], Keys(), timeout=1.0), 10,
               "token inference/inf-test withdrawn")
