"""The commands docker-compose.yml runs, run here as they are (no docker): the expert job fills the store that teleop's
synthetic operator replays, once; the router's healthcheck passes with a router and fails without one."""

from __future__ import annotations

import subprocess
import sys

import yaml

from services.teleop.settings import TeleopSettings
from shared.episodes import EpisodeStore
from tests.conftest import REPO, free_port, start_router, stop

SERVICES = yaml.safe_load((REPO / "docker-compose.yml").read_text())["services"]


def run_command(command: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    assert command[0] == "python", command
    return subprocess.run([sys.executable, *command[1:]], cwd=REPO, env={**env, "MUJOCO_GL": "egl",
                          "PYOPENGL_PLATFORM": "egl", "PATH": "/usr/bin:/bin"}, capture_output=True, text=True,
                          timeout=120)


def test_the_expert_job_writes_one_episode_for_the_synthetic_operator_and_keeps_it(tmp_path):
    job = SERVICES["expert"]
    store = tmp_path / "expert"
    env = {**job["environment"], "EW2D_TELEOP_EXPERT_STORE": str(store), "EW2D_EXPERT_TASK": "open_box"}
    first = run_command(job["command"], env)
    assert first.returncode == 0, first.stderr
    assert "one open_box episode" in first.stdout
    assert len(EpisodeStore(store, create=False)) == 1
    teleop_env = SERVICES["teleop"]["environment"]
    settings = TeleopSettings(source="synthetic", expert_store=store, robot_id=teleop_env["EW2D_TELEOP_ROBOT_ID"])
    assert settings.expert_store == store
    again = run_command(job["command"], env)
    assert again.returncode == 0 and "1 episode(s), kept" in again.stdout, again.stdout + again.stderr


def test_the_routers_healthcheck_needs_a_router_that_answers():
    probe = SERVICES["router"]["healthcheck"]["test"][1:]
    port = free_port()
    env = {"EW2D_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}"}
    router = start_router(port)
    try:
        up = run_command(probe, env)
        assert up.returncode == 0, up.stderr
    finally:
        assert stop(router, timeout=30) == 0
    down = run_command(probe, env)
    assert down.returncode != 0 and "Unable to connect" in down.stderr
