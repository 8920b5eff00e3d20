"""The real services under mutual TLS and the router's ACL: robot_sim (certificate robot0, a robot) and inference
(certificate inference, a driver) as processes on a secured router process, configured by ``EW2D_ZENOH_*`` only;
the robot executes the policy's chunks, so the ACL grants every message the loop needs, and a watcher with a
certificate and no role still sees the robot's status."""

from __future__ import annotations

import threading

import pytest

from shared.bus import BusSettings, Subscriber, open_session
from shared.keys import Keys
from shared.messages import RobotStatus
from tests.conftest import eventually, free_port, spawn, stop, wait_line
from tests.security.certs import CertificateAuthority


@pytest.mark.timeout(240)
def test_robot_sim_executes_the_inference_chunks_through_a_secured_router(tmp_path):
    ca = CertificateAuthority(tmp_path / "pki", "loop-ca")
    port = free_port()
    acl = {"EW2D_ZENOH_ACL_DRIVERS": "inference,teleop", "EW2D_ZENOH_ACL_ROBOTS": "robot0"}
    procs = [spawn("shared.bus", "--listen", f"tls/127.0.0.1:{port}", env={**ca.env("router"), **acl})]
    bus = {"EW2D_ZENOH_MODE": "client", "EW2D_ZENOH_CONNECT": f"tls/localhost:{port}", "EW2D_ZENOH_MULTICAST": "false"}
    try:
        wait_line(procs[0], "READY", 60)
        procs.append(spawn("services.robot_sim", "--port", "0", env={**bus, **ca.env("robot0")}))
        procs.append(spawn("services.inference", "--port", "0", "--checkpoint", "none",
                           env={**bus, **ca.env("inference")}))
        for p in procs[1:]:
            wait_line(p, "READY", 120)
        watcher = {k.removeprefix("EW2D_ZENOH_").lower(): v for k, v in {**bus, **ca.env("watcher")}.items()}
        seen: list[RobotStatus] = []
        lock = threading.Lock()

        def on_status(msg: RobotStatus, _key) -> None:
            with lock:
                seen.append(msg)

        with open_session(BusSettings(**watcher)) as session:
            with Subscriber(session, Keys().robot_status("robot0"), RobotStatus, on_status):
                eventually(lambda: any(m.counters.get("chunks_accepted", 0) > 0 for m in seen), 120,
                           "robot0 accepting a chunk of the inference service")
        last = seen[-1]
        assert last.counters["bad_messages"] == 0 and last.counters["chunks_rejected"] == 0
    finally:
        codes = [stop(p) for p in reversed(procs)]
    assert codes == [0, 0, 0]
