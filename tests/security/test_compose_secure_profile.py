"""The compose file's "secure" and "mesh" profiles, checked without docker: every ``EW2D_ZENOH_*`` variable a
service sets is a bus setting; the pki service's script, run as it is, makes certificates with which the
router-secure environment (paths moved to a temporary folder, endpoints to loopback) lets the inference's command
through to robot0 and refuses a session without a certificate; the mesh router joins the main router."""

from __future__ import annotations

import subprocess

import pytest
import yaml

from shared.bus import BusSettings, open_session
from shared.keys import Keys
from tests.conftest import REPO, eventually, free_port, spawn, stop, wait_line

COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]
BUS_VARS = {f"EW2D_ZENOH_{name.upper()}" for name in BusSettings.model_fields} | {"ZENOH_CONFIG"}
COMMAND = Keys().robot_teleop_cmd("robot0")


def _env(service: str, pki) -> dict[str, str]:
    env = {k: str(v) for k, v in (SERVICES[service].get("environment") or {}).items() if k.startswith("EW2D_ZENOH_")}
    return {k: v.replace("/pki/", f"{pki}/") for k, v in env.items()}


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pki")
    script = SERVICES["pki"]["command"][2].replace("$$", "$").replace("cd /pki", f"cd {folder}")
    subprocess.run(["sh", "-ec", script], check=True, capture_output=True)
    return folder


def test_every_bus_variable_in_the_compose_file_is_a_bus_setting():
    for name, svc in SERVICES.items():
        unknown = {k for k in (svc.get("environment") or {}) if k.startswith("EW2D_ZENOH_")} - BUS_VARS
        assert not unknown, f"{name}: {unknown} are not BusSettings fields"
    assert {"router-b", "robot1"} <= {n for n, s in SERVICES.items() if "mesh" in s.get("profiles", [])}
    assert "--connect tcp/router:7447" in SERVICES["router-b"]["command"]
    assert SERVICES["robot1"]["environment"]["EW2D_ZENOH_CONNECT"] == "tcp/router-b:7447"


def test_the_secure_profile_lets_the_driver_reach_the_robot_and_refuses_no_certificate(pki):
    for cn in ("router-secure", "robot0", "inference", "teleop", "alignment"):
        assert (pki / f"{cn}.pem").is_file() and (pki / f"{cn}.key").is_file()
    port = free_port()
    router_env = _env("router-secure", pki)
    router = spawn("shared.bus", "--listen", f"tls/127.0.0.1:{port}", env=router_env)
    try:
        wait_line(router, "READY", 60)
        loopback = {"EW2D_ZENOH_CONNECT": f"tls/localhost:{port}"}
        robot_env = {**_env("robot_sim-secure", pki), **loopback}
        robot = BusSettings(**{k.removeprefix("EW2D_ZENOH_").lower(): v for k, v in robot_env.items()})
        got: list[str] = []
        with open_session(robot) as session:
            sub = session.declare_subscriber(COMMAND, lambda s: got.append(s.payload.to_bytes().decode()))
            for service, payload, verdict in (("teleop-secure", None, "REFUSED"), ("inference-secure", "go", "PUT")):
                env = {**_env(service, pki), **loopback}
                if payload is None:  # the same service without its certificate
                    env = {k: v for k, v in env.items() if "CERTIFICATE" not in k and "PRIVATE_KEY" not in k}
                    env["EW2D_ZENOH_TLS_MTLS"] = "false"
                # a put racing the publisher's own shutdown can be lost on a loaded machine (nothing to do with the
                # access list): the authorised publisher tries again, up to three times, until robot0 has it
                for _ in range(1 if payload is None else 3):
                    proc = spawn("tests.bus.publish_once", "--key", COMMAND, "--payload", payload or "no-cert",
                                 env=env)
                    try:
                        assert wait_line(proc, " ", 60).startswith(verdict)
                    finally:
                        stop(proc)
                    if payload is None:
                        break
                    try:
                        eventually(lambda: bool(got), 5, "the command at robot0")
                        break
                    except AssertionError:
                        continue
            eventually(lambda: got == ["go"], 20, "the inference's command at robot0")
            sub.undeclare()
    finally:
        assert stop(router, timeout=30) == 0
