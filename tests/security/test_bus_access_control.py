"""The bus with mutual TLS and the router's ACL, through real processes: a router (``python -m shared.bus``)
configured by ``EW2D_ZENOH_TLS_*`` / ``EW2D_ZENOH_ACL_*`` only; a driver's command reaches the robot, a client with
a valid certificate but no driver role publishes a command that never arrives, and clients without a certificate
of the CA (none, another CA's, plain TCP) are refused their session."""

from __future__ import annotations

import threading

import pytest

from shared.bus import BusSettings, open_session
from shared.keys import Keys
from tests.conftest import eventually, free_port, spawn, stop, wait_line
from tests.security.certs import CertificateAuthority

KEYS = Keys()
COMMAND = KEYS.robot_teleop_cmd("r0")


def _settings(env: dict[str, str], port: int) -> BusSettings:
    tls = {k.removeprefix("EW2D_ZENOH_").lower(): v for k, v in env.items()}
    return BusSettings(mode="client", connect=[f"tls/localhost:{port}"], multicast=False, **tls)


def _publish(env: dict[str, str], endpoint: str, payload: str, key: str = COMMAND) -> str:
    """Run a client process putting ``payload`` on ``key``; its verdict line (PUT / REFUSED)."""
    proc = spawn("tests.bus.publish_once", "--key", key, "--payload", payload,
                 env={"EW2D_ZENOH_MODE": "client", "EW2D_ZENOH_CONNECT": endpoint, "EW2D_ZENOH_MULTICAST": "false",
                      **env})
    try:
        line = wait_line(proc, " ", timeout=60)
        proc.wait(30)
    finally:
        stop(proc)
    return line.strip()


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pki")
    return CertificateAuthority(folder / "ca", "bus-ca"), CertificateAuthority(folder / "other", "other-ca")


@pytest.fixture(scope="module")
def secure_router(pki):
    ca, _ = pki
    port = free_port()
    env = {**ca.env("router"), "EW2D_ZENOH_ACL_DRIVERS": "teleop,inference", "EW2D_ZENOH_ACL_ROBOTS": "robot0"}
    proc = spawn("shared.bus", "--listen", f"tls/127.0.0.1:{port}", env=env)
    try:
        wait_line(proc, "READY", 60)
        yield port
    finally:
        assert stop(proc, timeout=30) == 0


def test_a_driver_reaches_the_robot_and_an_unauthorised_command_never_arrives(pki, secure_router):
    ca, other = pki
    port = secure_router
    endpoint = f"tls/localhost:{port}"
    got: list[str] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append(sample.payload.to_bytes().decode())

    with open_session(_settings(ca.env("robot0"), port)) as robot:
        sub = robot.declare_subscriber(COMMAND, on_sample)
        # a valid certificate, no driver role: its session opens, its subscriber matches, the router drops the put
        assert _publish(ca.env("observer"), endpoint, "from-observer") == f"PUT {COMMAND}"
        # no certificate, another CA's certificate under a driver's name, plain TCP: no session at all
        assert _publish(ca.env(None), endpoint, "no-cert").startswith("REFUSED")
        forged = {**ca.env(None), "EW2D_ZENOH_TLS_MTLS": "true"}
        forged["EW2D_ZENOH_TLS_CERTIFICATE"], forged["EW2D_ZENOH_TLS_PRIVATE_KEY"] = map(str, other.issue("teleop"))
        assert _publish(forged, endpoint, "forged").startswith("REFUSED")
        assert _publish({}, f"tcp/127.0.0.1:{port}", "plain").startswith("REFUSED")
        # the driver, after all of them: once its command arrived, the earlier ones would have too
        assert _publish(ca.env("teleop"), endpoint, "from-teleop") == f"PUT {COMMAND}"
        eventually(lambda: "from-teleop" in got, 20, "the driver's command at the robot")
        sub.undeclare()
    assert got == ["from-teleop"]


def test_the_robot_role_may_not_drive_and_a_driver_may_not_pose_as_the_robot(pki, secure_router):
    """Roles are per key family: robot0 publishing a command, or a driver publishing an observation, is dropped
    while the same key's authorised publisher gets through."""
    ca, _ = pki
    port = secure_router
    endpoint = f"tls/localhost:{port}"
    obs_key = KEYS.robot_obs("r0")
    got: list[tuple[str, str]] = []
    with open_session(_settings(ca.env("observer"), port)) as watcher:
        subs = [watcher.declare_subscriber(k, lambda s: got.append((str(s.key_expr), s.payload.to_bytes().decode())))
                for k in (COMMAND, obs_key)]
        assert _publish(ca.env("robot0"), endpoint, "robot-drives") == f"PUT {COMMAND}"
        assert _publish(ca.env("inference"), endpoint, "inference-poses", obs_key) == f"PUT {obs_key}"
        assert _publish(ca.env("inference"), endpoint, "inference-drives") == f"PUT {COMMAND}"
        assert _publish(ca.env("robot0"), endpoint, "robot-observes", obs_key) == f"PUT {obs_key}"
        eventually(lambda: len(got) >= 2, 20, "the authorised command and observation")
        for s in subs:
            s.undeclare()
    assert sorted(got) == sorted([(COMMAND, "inference-drives"), (obs_key, "robot-observes")])


def test_settings_refuse_an_acl_without_mutual_tls_naming_the_field(pki, tmp_path):
    ca, _ = pki
    with pytest.raises(ValueError, match="acl_drivers"):
        BusSettings(acl_drivers=["teleop"])
    with pytest.raises(ValueError, match="tls_certificate"):
        BusSettings(tls_root_ca=ca.cert, tls_mtls=True)
    with pytest.raises(ValueError, match="tls_root_ca"):
        BusSettings(tls_root_ca=tmp_path / "missing.pem")
    with pytest.raises(ValueError, match="tls_private_key"):
        BusSettings(tls_certificate=ca.cert)
