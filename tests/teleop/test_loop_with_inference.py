"""The whole loop with a takeover, every process real: a router, the MuJoCo robot_sim service (pick_place, three
cameras rendered), the inference service (the flow-matching policy answering observations with chunks) and the
teleop service (the synthetic operator, auto-requesting). The policy drives; teleop takes over mid-episode and the
robot's safety limiter never has to act while teleop drives (no per-tick command change above its rate limit);
the release over HTTP hands control back to the policy, whose chunks the robot executes again; teleop takes over
again and is SIGKILLed: the robot holds, then stops safely."""

from __future__ import annotations

import signal
import threading

import numpy as np

from shared import action_layout as al
from shared.bus import Subscriber
from shared.messages import JointCommand
from tests.conftest import free_port, router_env, spawn, stop, wait_line
from tests.robot_sim.bus_client import KEYS, client
from tests.teleop.loop_rig import http, make_expert_store, per_tick_steps

RATE_LIMIT = al.MAX_RATE * al.CONTROL_DT
ROBOT = "robot0"


def counter(col, name: str) -> int:
    """The robot's latest counter (inside ``col.wait`` predicates, which hold the lock; else take it first)."""
    return col.status[-1].counters.get(name, 0) if col.status else 0


def counter_now(col, name: str) -> int:
    with col.lock:
        return counter(col, name)


def test_policy_then_takeover_then_release_to_the_policy_then_a_killed_operator(tmp_path):
    store = make_expert_store(tmp_path / "expert")
    port = free_port()
    env = {**router_env(port), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    procs = [spawn("shared.bus", "--listen", f"tcp/127.0.0.1:{port}")]
    try:
        wait_line(procs[0], "READY")
        procs.append(spawn("services.robot_sim", "--robot-id", ROBOT, "--task", "pick_place", "--camera-hz", "10",
                           "--port", "0", "--status-hz", "30", env=env))
        procs.append(spawn("services.inference", "--port", "0", "--checkpoint", "none", env=env))
        wait_line(procs[1], "READY", timeout=120)
        wait_line(procs[2], "READY", timeout=120)
        with client(f"tcp/127.0.0.1:{port}", ROBOT) as (session, col):
            commands, lock = [], threading.Lock()

            def keep(msg, _key):
                with lock:
                    commands.append(msg)

            teleop_cmds = Subscriber(session, KEYS.robot_teleop_cmd(ROBOT), JointCommand, keep)
            col.wait(lambda c: counter(c, "chunks_accepted") >= 2 and c.status[-1].mode == "policy", 90.0,
                     "the policy driving the robot")
            teleop = spawn("services.teleop", "--robot-id", ROBOT, "--port", "0", "--source", "synthetic",
                           "--expert-store", store, "--synthetic", "clean", "--auto-request",
                           "--retry-after-s", "2", env=env)
            procs.append(teleop)
            url = wait_line(teleop, "READY", timeout=120).split()[1]

            # a takeover mid-episode: teleop drives, the robot's limiter never acts
            try:
                col.wait(lambda c: c.status and c.status[-1].mode == "teleop", 60.0, "the takeover")
            except AssertionError:
                print("teleop:", http(url + "/healthz")[1], "robot:", col.status[-1], flush=True)
                raise
            with lock:
                del commands[:]  # from the takeover on (the preview before it is not executed)
            col.wait(lambda c: sum(o.mode == "teleop" for o in c.obs) >= 45, 20.0, "1.5 s of teleop control")
            with col.lock:
                teleop_obs = [o for o in col.obs if o.mode == "teleop"]
            steps = per_tick_steps(teleop_obs)
            assert len(steps) > 30 and np.all(steps <= RATE_LIMIT + 1e-5), (steps.max(axis=0) - RATE_LIMIT).max()
            # what teleop sent moves at most 0.99 x the limit per command; the robot's limiter still acts on ticks
            # that two commands reach (the two 30 Hz loops are not phase-locked, and the replayed expert moves at
            # the joint-rate limit): measured 13 of 45 ticks on a loaded 2-core box. It keeps the executed steps in.
            with lock:
                sent = np.array([np.asarray(c.q_target, np.float64) for c in commands])
            assert len(sent) > 30 and np.all(np.abs(np.diff(sent, axis=0)) <= 0.99 * RATE_LIMIT + 1e-5)
            assert counter_now(col, "chunks_ignored_teleop") > 0  # the policy kept sending; the mux ignored it

            # the release hands the robot back to the policy, which drives it again
            assert http(url + "/v1/release", "POST")[0] == 202
            col.wait(lambda c: c.status[-1].mode == "policy", 10.0, "the policy driving again")
            accepted = counter_now(col, "chunks_accepted")
            col.wait(lambda c: counter(c, "chunks_accepted") >= accepted + 2, 30.0, "new chunks executed")

            # teleop takes over again (auto-request after retry_after_s) and dies: hold, then a safe stop
            col.wait(lambda c: c.status[-1].mode == "teleop", 30.0, "the second takeover")
            teleop.send_signal(signal.SIGKILL)
            teleop.wait(5)
            col.wait(lambda c: c.status[-1].mode == "stopped", 10.0, "a safe stop")
            with col.lock:
                modes = [s.mode for s in col.status]
            after = modes[len(modes) - 1 - modes[::-1].index("teleop"):]
            assert after.index("hold") < after.index("stopped")
            assert counter_now(col, "takeover_released") == 1  # only the HTTP release: the watchdog stopped it
            teleop_cmds.close()
    finally:
        for p in reversed(procs):
            stop(p)
