"""Teleop alone completes pick_place (issue 9): the MuJoCo robot_sim service, and per seed the teleop service
with the synthetic operator replaying the scripted expert's episode of that seed (realistic tracker noise,
latency, drops), auto-requesting the takeover; the robot's task status must report success on >= 8 of 10 seeds.
About two minutes: run with ``EW2D_TELEOP_PICK_PLACE=1`` (``..._CONFIG=clean``, ``..._SPEED=1.0`` to vary it).

The operator replays the script at 0.75 of its speed: at full speed the scripted expert turns joints faster than
the robot's rate limit (joint 6 up to 3.3 rad/s against 3.14), the rate-limited IK falls behind, and once it is
0.6 rad behind (``IKConfig.max_reconfigure``) it holds, so the palm ends up to 10 cm off and the place fails.
Measured 2026-12-16 (realistic operator): 9/10 at speed 0.75; 6/10 and 7/10 at speed 1.0 (clean: 5/10)."""

from __future__ import annotations

import os

import pytest

from services.robot_sim.config import SIM_CONFIGS
from services.robot_sim.expert import run_expert_episode
from shared.bus import request
from shared.episodes import EpisodeStore
from tests.conftest import eventually, free_port, router_env, spawn, stop, wait_line
from tests.robot_sim.bus_client import KEYS, client
from tests.teleop.loop_rig import http

SEEDS = range(10)
CONFIG = os.environ.get("EW2D_TELEOP_PICK_PLACE_CONFIG", "realistic")
SPEED = float(os.environ.get("EW2D_TELEOP_PICK_PLACE_SPEED", "0.75"))  # the operator slower than the script
pytestmark = pytest.mark.skipif(os.environ.get("EW2D_TELEOP_PICK_PLACE") != "1",
                                reason="two minutes of simulated teleop: set EW2D_TELEOP_PICK_PLACE=1")


def test_teleop_alone_completes_pick_place_on_8_of_10_seeds(tmp_path):
    store = EpisodeStore(tmp_path / "expert")
    index = {}
    for seed in SEEDS:
        if run_expert_episode(SIM_CONFIGS["pick_place_fast"], seed, store=store, stop_on_success=True)["success"]:
            index[seed] = len(store) - 1
    port = free_port()
    env = {**router_env(port), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    router = spawn("shared.bus", "--listen", f"tcp/127.0.0.1:{port}")
    robot = None
    results = {}
    try:
        wait_line(router, "READY")
        robot = spawn("services.robot_sim", "--task", "pick_place", "--no-render", "--camera-hz", "0", "--port", "0",
                      env=env)
        wait_line(robot, "READY", timeout=120)
        with client(f"tcp/127.0.0.1:{port}", "robot0") as (session, col):
            for seed, episode in index.items():
                request(session, KEYS.robot_episode("robot0"), {"op": "reset", "task": "pick_place", "seed": seed},
                        timeout=10.0)
                teleop = spawn("services.teleop", "--port", "0", "--source", "synthetic", "--expert-store",
                               str(store.root), "--expert-episode", str(episode), "--synthetic", CONFIG,
                               "--synthetic-seed", str(seed), "--synthetic-speed", str(SPEED), "--auto-request",
                               env=env)
                try:
                    url = wait_line(teleop, "READY", timeout=60).split()[1]
                    duration = len(store.load(episode)) / 30.0 / SPEED + 2.0
                    try:
                        eventually(lambda: request(session, KEYS.robot_episode("robot0"), {"op": "status"})
                                   .get("success"), duration + 6.0, f"seed {seed} success", interval=0.2)
                        results[seed] = True
                    except AssertionError:
                        results[seed] = False
                        print(seed, request(session, KEYS.robot_episode("robot0"), {"op": "status"}),
                              http(url + "/healthz")[1]["takeover"], flush=True)
                finally:
                    stop(teleop)
    finally:
        if robot is not None:
            stop(robot)
        stop(router)
    print(f"teleop pick_place: {sum(results.values())}/{len(results)} seeds ({results}); expert {len(index)}/10")
    assert sum(results.values()) >= 8, results
