"""Teleop alone completes pick_place (issue 9): the MuJoCo robot_sim service, and per seed the teleop service
with the synthetic operator replaying the scripted expert's episode of that seed (realistic tracker noise,
latency, drops), auto-requesting the takeover; the robot's task status must report success on >= 8 of 10 seeds.
``EW2D_TELEOP_PICK_PLACE_CONFIG=clean`` / ``..._SPEED=0.75`` vary the operator.

The operator replays the script at its own speed. The script turns joints at the robot's rate limit and passes
the wrist singularity (joint 5 ~ 0), where a small turn of the hand needs joints 4 and 6 to counter-rotate by a
radian: the IK chases that solution at the rate limit (same branch: the palm stays on its line) instead of holding.
Measured 2026-12-16 (realistic operator, full speed, one run each): 8/10 with the IK change alone (seeds 7 and 9
missed the place), 10/10 once no preview was sent while a request awaited its answer; before the IK change
6-7/10 at full speed and 9/10 at 0.75 of it. 2026-12-24: CI saw 7/10 (seeds 1, 7, 8: block lifted, not placed), local
runs 9/10 and 10/10 with late successes that came only after the release: the replayed episodes were cut at the
success instant, ending with the fingers just leaving the block. Replaying the whole plan (release and retreat):
10/10 in each run since. On a miss the robot's status prints ``diagnostics`` (block to pad, height, touched). About two minutes; ``EW2D_TELEOP_PICK_PLACE=0`` skips it."""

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
SPEED = float(os.environ.get("EW2D_TELEOP_PICK_PLACE_SPEED", "1.0"))  # < 1: an operator slower than the script
pytestmark = pytest.mark.skipif(os.environ.get("EW2D_TELEOP_PICK_PLACE") == "0",
                                reason="two minutes of simulated teleop: EW2D_TELEOP_PICK_PLACE=0 skips it")


def test_teleop_alone_completes_pick_place_on_8_of_10_seeds(tmp_path):
    store = EpisodeStore(tmp_path / "expert")
    index = {}
    for seed in SEEDS:
        # the whole plan, release and retreat included: an episode cut at the success instant ends with the
        # fingers just leaving the block, so a replay lagging by a tick could end still touching it
        if run_expert_episode(SIM_CONFIGS["pick_place_fast"], seed, store=store)["success"]:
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
                        print(seed, request(session, KEYS.robot_episode("robot0"), {"op": "status"}),  # with its diagnostics
                              http(url + "/healthz")[1]["takeover"], flush=True)
                finally:
                    stop(teleop)
    finally:
        if robot is not None:
            stop(robot)
        stop(router)
    print(f"teleop pick_place: {sum(results.values())}/{len(results)} seeds ({results}); expert {len(index)}/10")
    assert sum(results.values()) >= 8, results
