"""The policy server needs no bus to start: it serves HTTP with no router ("bus": "connecting"), joins the router
that appears 5 s later (chunks flow over zenoh), and keeps serving across a router kill and restart -- the same
server process throughout. Every part is a real OS process."""

from __future__ import annotations

import threading
import time

import httpx

from shared.bus import BusSettings, Publisher, Subscriber, open_session
from shared.keys import Keys
from shared.messages import ActionChunk, Observation
from tests.conftest import eventually, free_port, router_env, spawn, start_router, stop, wait_line
from tests.inference.helpers import make_obs


def _chunks_flow(bus_port: int, robot_id: str, timeout: float = 30.0) -> ActionChunk:
    """Publish observations (a fresh session on the router) until the server answers one with a chunk."""
    got: list[ActionChunk] = []
    done = threading.Event()
    keys = Keys()
    with open_session(BusSettings(connect=[f"tcp/127.0.0.1:{bus_port}"])) as session:
        sub = Subscriber(session, keys.robot_chunk(robot_id), ActionChunk, lambda m, k: (got.append(m), done.set()))
        pub = Publisher(session, keys.robot_obs(robot_id), Observation)
        obs = make_obs(seed=1, robot_id=robot_id)
        eventually(lambda: pub.put(obs) and done.wait(0.3), timeout, f"a chunk for {robot_id} over zenoh")
        sub.close()
        pub.close()
    return got[0]


def test_http_first_router_later_then_router_restart():
    bus_port, http_port = free_port(), free_port()
    server = spawn("services.inference", "--port", str(http_port), "--instance", "resilient", "--checkpoint", "none",
                   env=router_env(bus_port))
    router = None
    try:
        wait_line(server, "READY", timeout=120)
        with httpx.Client(base_url=f"http://127.0.0.1:{http_port}", timeout=30) as http:
            assert http.get("/healthz").json()["bus"] == "connecting"
            time.sleep(5.0)  # the scenario under test: the router appears 5 s after the service
            assert http.get("/healthz").json()["bus"] == "connecting" and server.poll() is None
            router = start_router(bus_port)
            eventually(lambda: http.get("/healthz").json()["bus"] == "connected", 20, "server joins the router")
            first = _chunks_flow(bus_port, "late")
            assert first.actions.shape == (50, 24)

            stop(router)
            eventually(lambda: http.get("/healthz").json()["bus"] == "connecting", 20, "router loss is reported")
            router = start_router(bus_port)
            eventually(lambda: http.get("/healthz").json()["bus"] == "connected", 20, "rejoins the new router")
            again = _chunks_flow(bus_port, "late")
            assert again.actions.shape == (50, 24)
            assert server.poll() is None  # the same process served throughout
    finally:
        assert stop(server) == 0
        if router is not None:
            stop(router)
