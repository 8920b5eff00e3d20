"""docker-compose.yml's structure, checked without docker: every long-running service has a healthcheck and a
restart policy, one-shot jobs are waited for; the "host" profile mirrors the default services on the host's
network, bound to 127.0.0.1; published ports bind 127.0.0.1; the images are the Dockerfile's, one per extra; only
keys Debian's docker-compose 1.29 knows are used; every ${VAR} has a default."""

from __future__ import annotations

import re
import tomllib

import yaml

from tests.conftest import REPO

COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]
DEFAULT = {n: s for n, s in SERVICES.items() if not s.get("profiles")}
HOST = {n: s for n, s in SERVICES.items() if "host" in s.get("profiles", [])}
EXTRAS = set(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"])
# the service keys (and healthcheck keys) of the compose spec that docker-compose 1.29 also accepts
V129_KEYS = {"build", "cap_add", "command", "depends_on", "environment", "healthcheck", "image", "network_mode",
             "ports", "profiles", "restart", "volumes"}
HEALTH_KEYS = {"test", "interval", "timeout", "retries", "start_period"}


def one_shot(name: str) -> bool:
    return SERVICES[name]["restart"] == "no"


def test_every_service_has_a_restart_policy_and_the_long_running_ones_a_healthcheck():
    for name, svc in SERVICES.items():
        assert svc.get("restart") in ("no", "unless-stopped", "always", "on-failure"), f"{name}: restart"
        if one_shot(name):
            waiting = [n for n, s in SERVICES.items() if isinstance(s.get("depends_on"), dict)
                       and s["depends_on"].get(name, {}).get("condition") == "service_completed_successfully"]
            assert waiting, f"{name}: a one-shot job nobody waits for"
            continue
        test = svc.get("healthcheck", {}).get("test")
        assert test and test[0] == "CMD" and test[1] == "python", f"{name}: healthcheck {test}"
        assert set(svc["healthcheck"]) <= HEALTH_KEYS, f"{name}: healthcheck keys {set(svc['healthcheck'])}"


def test_http_healthchecks_ask_the_port_the_service_serves():
    for name, svc in SERVICES.items():
        cmd = svc.get("command")
        if not isinstance(cmd, str) or " --port " not in cmd:
            continue
        port = cmd.split(" --port ")[1].split()[0]
        assert f"http://127.0.0.1:{port}/healthz" in svc["healthcheck"]["test"][-1], name


def test_the_routers_healthcheck_opens_a_bus_session_or_a_tcp_connection():
    for name, svc in SERVICES.items():
        if isinstance(svc.get("command"), str) and svc["command"].startswith("python -m shared.bus"):
            probe = svc["healthcheck"]["test"][-1]
            assert "open_session" in probe or "create_connection" in probe, name


def test_the_host_profile_mirrors_the_default_services_on_the_host_network():
    assert set(HOST) == {f"{n}-host" for n in DEFAULT}
    router_port = "${EW2D_ROUTER_PORT:-7447}"
    for name, svc in DEFAULT.items():
        twin = HOST[f"{name}-host"]
        assert twin["network_mode"] == "host" and "ports" not in twin, name
        assert twin["image"] == svc["image"] and twin["build"] == svc["build"], name
        assert twin["restart"] == svc["restart"], name
        assert twin.get("volumes") == svc.get("volumes"), name
        assert (twin.get("command") or "")[:24] == (svc.get("command") or "")[:24], name  # the same module
        env, twin_env = svc.get("environment") or {}, twin.get("environment") or {}
        assert set(env) <= set(twin_env), f"{name}: {set(env) - set(twin_env)} missing in the host twin"
        if "EW2D_ZENOH_CONNECT" in twin_env:
            assert twin_env["EW2D_ZENOH_CONNECT"] == f"tcp/127.0.0.1:{router_port}", name
        deps = twin.get("depends_on") or []
        assert sorted(deps) == sorted(f"{d}-host" for d in (svc.get("depends_on") or [])), name
        if isinstance(twin.get("command"), str):
            assert "0.0.0.0" not in twin["command"], f"{name}-host binds every interface of the host"


def test_published_ports_bind_loopback_only():
    for name, svc in SERVICES.items():
        for port in svc.get("ports", []):
            assert str(port).startswith("127.0.0.1:"), f"{name}: {port}"


def test_images_are_the_dockerfiles_one_per_extra():
    by_image: dict[str, set[str]] = {}
    for name, svc in SERVICES.items():
        build = svc["build"]
        assert build["context"] == "." and "dockerfile" not in build, name
        extras = build["args"]["EXTRAS"]
        assert extras == "" or extras in EXTRAS, f"{name}: EXTRAS {extras!r}"
        assert extras != "all", f"{name}: an image installs its service's extra only"
        assert set(build["args"]) == {"EXTRAS", "BASE_IMAGE", "EXTRA_CA_CERT", "PIP_EXTRA_INDEX_URL"}, name
        by_image.setdefault(svc["image"], set()).add(extras)
    assert all(len(e) == 1 for e in by_image.values()), by_image
    assert by_image["ew2d-core:latest"] == {""}


def test_teleop_runs_the_synthetic_operator_on_the_expert_jobs_store():
    for suffix in ("", "-host"):
        teleop, expert = SERVICES[f"teleop{suffix}"], SERVICES[f"expert{suffix}"]
        env = teleop["environment"]
        assert env["EW2D_TELEOP_SOURCE"] == "${EW2D_TELEOP_SOURCE:-synthetic}"
        assert env["EW2D_TELEOP_EXPERT_STORE"] == expert["environment"]["EW2D_TELEOP_EXPERT_STORE"]
        assert teleop["volumes"] == ["data:/app/data:ro"] and expert["volumes"] == ["data:/app/data"]
        assert teleop["depends_on"][f"expert{suffix}"] == {"condition": "service_completed_successfully"}
    assert "data" in COMPOSE["volumes"]


def test_checkpoints_come_from_the_runs_folder_read_only():
    for name in ("inference", "alignment", "inference-host", "alignment-host"):
        assert SERVICES[name]["volumes"] == ["${EW2D_RUNS_DIR:-./runs}:/app/runs:ro"], name


def test_only_keys_docker_compose_1_29_knows():
    assert "version" not in COMPOSE
    assert set(COMPOSE) <= {"services", "volumes"} | {k for k in COMPOSE if k.startswith("x-")}
    for name, svc in SERVICES.items():
        assert set(svc) <= V129_KEYS, f"{name}: {set(svc) - V129_KEYS}"


def strings(node) -> list[str]:
    if isinstance(node, dict):
        return [s for k, v in node.items() for s in strings(k) + strings(v)]
    if isinstance(node, list):
        return [s for v in node for s in strings(v)]
    return [node] if isinstance(node, str) else []


def test_every_variable_has_a_default():
    refs = [r for s in strings(COMPOSE) for r in re.findall(r"(?<!\$)\$\{([^}]*)\}", s)]
    assert refs
    for ref in refs:
        assert re.fullmatch(r"[A-Z0-9_]+:-[^}]*", ref), f"${{{ref}}} has no default"
