"""Process rig for the teleop service tests: a router (``python -m shared.bus``), the robot_sim service with the
FakeRobot backend (``tests.robot_sim.fake_service``), the teleop service, and a test-side bus client."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable

import numpy as np

from services.robot_sim.config import SIM_CONFIGS
from services.robot_sim.expert import run_expert_episode
from shared.episodes import EpisodeStore
from tests.conftest import free_port, router_env, spawn, stop, wait_line
from tests.robot_sim.bus_client import Collector, client

ROBOT = "fake7"
ROBOT_FLAGS = ("--robot-id", ROBOT, "--camera-hz", "0", "--hold-after-s", "0.15", "--stop-after-s", "0.5",
               "--status-hz", "30")


def make_expert_store(root) -> str:
    """One successful scripted pick_place episode (source R) in a new EpisodeStore at ``root``."""
    store = EpisodeStore(root)
    assert run_expert_episode(SIM_CONFIGS["pick_place_fast"], 1, store=store, stop_on_success=True)["success"]
    return str(root)


def http(url: str, method: str = "GET") -> tuple[int, dict]:
    req = urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


@dataclass
class Loop:
    session: object
    col: Collector
    teleop: object
    url: str

    def health(self) -> dict:
        return http(self.url + "/healthz")[1]

    def robot_events(self, kind: str) -> list:
        return [e for e in self.col.events if e.kind == kind and e.header.source.startswith("robot_sim/")]

    def teleop_obs(self) -> list:
        return [o for o in self.col.obs if o.mode == "teleop"]


@contextmanager
def running_loop(*teleop_flags: str, before_teleop: Callable[[object, Collector], None] | None = None):
    """Router + fake robot + teleop (``teleop_flags`` added); yields a ``Loop``. Everything is stopped after.
    ``before_teleop(session, collector)`` runs once the robot publishes, before teleop starts."""
    port = free_port()
    env = router_env(port)
    procs = [spawn("shared.bus", "--listen", f"tcp/127.0.0.1:{port}")]
    try:
        wait_line(procs[0], "READY")
        procs.append(spawn("tests.robot_sim.fake_service", *ROBOT_FLAGS, "--port", "0", env=env))
        wait_line(procs[1], "READY", timeout=120)
        with client(f"tcp/127.0.0.1:{port}", ROBOT) as (session, col):
            if before_teleop is not None:
                col.wait(lambda c: c.obs, 10.0, "an observation of the robot")
                before_teleop(session, col)
            procs.append(spawn("services.teleop", "--robot-id", ROBOT, "--port", "0", *teleop_flags, env=env))
            url = wait_line(procs[2], "READY", timeout=120).split()[1]
            yield Loop(session, col, procs[2], url)
    finally:
        for p in reversed(procs):
            stop(p)


def per_tick_steps(obs: list) -> np.ndarray:
    """|last_command(k+1) - last_command(k)| over consecutive ticks (rows), gaps in seq skipped."""
    obs = sorted(obs, key=lambda o: o.header.seq)
    rows = [np.abs(np.asarray(b.last_command, np.float64) - np.asarray(a.last_command, np.float64))
            for a, b in zip(obs, obs[1:]) if b.header.seq == a.header.seq + 1]
    return np.array(rows)
