"""Beyond one machine, by configuration alone: two router processes on loopback (B joins A with ``--connect``),
a client of each configured only by ``EW2D_ZENOH_*``; a publisher on B's side reaches a subscriber on A's side and
the liveliness of a service on B is seen from A. The same with mutual TLS and the ACL on both routers, each
naming the other as a router."""

from __future__ import annotations

import pytest

from shared.bus import BusSettings, alive_services, declare_alive, open_session
from shared.keys import Keys
from tests.conftest import eventually, free_port, router_env, spawn, stop, wait_line
from tests.security.certs import CertificateAuthority

KEYS = Keys()
COMMAND = KEYS.robot_teleop_cmd("r0")


def _router(listen: str, *connect: str, env: dict | None = None):
    proc = spawn("shared.bus", "--listen", listen, *[a for c in connect for a in ("--connect", c)], env=env)
    wait_line(proc, "READY", 60)
    return proc


def _publish_from(env: dict[str, str], payload: str) -> str:
    proc = spawn("tests.bus.publish_once", "--key", COMMAND, "--payload", payload, env=env)
    try:
        line = wait_line(proc, " ", 60).strip()
        assert proc.wait(30) == 0, line
    finally:
        stop(proc)
    return line


def _client_settings(env: dict[str, str]) -> BusSettings:
    """BusSettings of a client from the same variables a service process reads."""
    return BusSettings(**{k.removeprefix("EW2D_ZENOH_").lower(): v for k, v in env.items()})


def _exchange(env_a: dict[str, str], env_b: dict[str, str]) -> None:
    got: list[str] = []
    with open_session(_client_settings(env_a)) as a, open_session(_client_settings(env_b)) as b:
        sub = a.declare_subscriber(COMMAND, lambda s: got.append(s.payload.to_bytes().decode()))
        assert _publish_from(env_b, "via-b") == f"PUT {COMMAND}"  # waits until A's subscriber is known on B
        eventually(lambda: got == ["via-b"], 20, "B's publication at A's subscriber")
        token = declare_alive(b, KEYS, "teleop", "host-b")
        eventually(lambda: ("teleop", "host-b") in alive_services(a, KEYS, timeout=2.0), 20,
                   "the liveliness of a service on B, seen from A")
        token.undeclare()
        sub.undeclare()


def test_a_publisher_on_router_b_reaches_a_subscriber_on_router_a():
    pa, pb = free_port(), free_port()
    ra = _router(f"tcp/127.0.0.1:{pa}")
    try:
        rb = _router(f"tcp/127.0.0.1:{pb}", f"tcp/127.0.0.1:{pa}")
        try:
            _exchange(router_env(pa), router_env(pb))
        finally:
            assert stop(rb, timeout=30) == 0
    finally:
        assert stop(ra, timeout=30) == 0


@pytest.mark.timeout(120)
def test_a_mesh_with_mutual_tls_and_the_acl_on_both_routers(tmp_path):
    ca = CertificateAuthority(tmp_path, "mesh-ca")
    pa, pb = free_port(), free_port()
    acl = {"EW2D_ZENOH_ACL_DRIVERS": "teleop", "EW2D_ZENOH_ACL_ROBOTS": "robot0"}
    ra = _router(f"tls/127.0.0.1:{pa}", env={**ca.env("router-a"), **acl, "EW2D_ZENOH_ACL_ROUTERS": "router-b"})
    try:
        rb = _router(f"tls/127.0.0.1:{pb}", f"tls/localhost:{pa}",
                     env={**ca.env("router-b"), **acl, "EW2D_ZENOH_ACL_ROUTERS": "router-a"})
        try:
            def client(port: int, name: str) -> dict[str, str]:
                return {**router_env(port), "EW2D_ZENOH_CONNECT": f"tls/localhost:{port}", **ca.env(name)}

            _exchange(client(pa, "robot0"), client(pb, "teleop"))
        finally:
            assert stop(rb, timeout=30) == 0
    finally:
        assert stop(ra, timeout=30) == 0
