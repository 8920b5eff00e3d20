"""robot_sim (FakeRobot backend) as an OS process started before any router: HTTP answers at once with the bus
"connecting" and the control loop waiting; the router appears 5 s later and observations flow; the router is
killed and restarted and observations flow again, from the same process."""

from __future__ import annotations

import time

import httpx

from tests.conftest import eventually, free_port, router_env, spawn, start_router, stop, wait_line
from tests.robot_sim.bus_client import client

FLAGS = ("--robot-id", "nobus", "--cameras", "top", "--image-height", "24", "--image-width", "32",
         "--status-hz", "30")


def _observations_flow(endpoint: str) -> None:
    with client(endpoint, "nobus") as (_, col):
        col.wait(lambda c: len(c.obs) >= 5, 20.0, "5 observations from robot nobus")


def test_serves_http_without_a_router_and_joins_it_later():
    bus_port, http_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{bus_port}"
    proc = spawn("tests.robot_sim.fake_service", *FLAGS, "--port", str(http_port), env=router_env(bus_port))
    router = None
    try:
        line = wait_line(proc, "READY", timeout=60)
        assert line.strip() == f"READY http://127.0.0.1:{http_port}"
        with httpx.Client(base_url=f"http://127.0.0.1:{http_port}", timeout=10) as http:
            h = http.get("/healthz").json()
            assert (h["bus"], h["control"], h["robot_id"]) == ("connecting", "waiting_for_bus", "nobus")
            r = http.get("/v1/status")
            assert r.status_code == 503 and r.json()["detail"].startswith("status:")
            time.sleep(5.0)  # the scenario under test: the router appears 5 s after the service
            router = start_router(bus_port)
            eventually(lambda: http.get("/healthz").json()["bus"] == "connected", 20, "robot_sim joins the router")
            _observations_flow(endpoint)
            st = eventually(lambda: http.get("/v1/status").json(), 10, "a RobotStatus over HTTP")
            assert st["robot_id"] == "nobus" and st["counters"]["ticks"] > 0
            assert http.get("/healthz").json()["control"] == "running"

            stop(router)
            eventually(lambda: http.get("/healthz").json()["bus"] == "connecting", 20, "router loss reported")
            router = start_router(bus_port)
            eventually(lambda: http.get("/healthz").json()["bus"] == "connected", 20, "rejoins the new router")
            _observations_flow(endpoint)
        assert proc.poll() is None
        proc.terminate()
        assert proc.wait(15) == 0
    finally:
        stop(proc)
        if router is not None:
            stop(router)
