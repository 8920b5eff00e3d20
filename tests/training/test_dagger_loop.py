"""DAgger over the real loop, every part an OS process: a router, robot_sim (whose status carries the scene), a
policy service holding the robot still, and per failure two teleop services (one takes over holding still, the
second replays the recovery planned from the held robot, both with ``--record``). The detector fires on the
status stream, each takeover is requested over teleop's HTTP API and engaged by the robot, the operator's motion
runs, the release hands the robot back; the stored episode has ``intervention`` True on one block of ticks, the
operator's packets beside them, no command jump above the rate limit in it. Plus: a scene captured from a robot
and restored in another continues identically."""

from __future__ import annotations

import numpy as np

from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.teleop.recorder import load_signals
from shared import action_layout as al
from shared.episodes import EpisodeStore
from training.dagger.config import DaggerConfig
from training.dagger.loop import collect_over_processes
from training.dagger.scene import SceneState, capture, restore


def test_a_restored_scene_continues_exactly_like_the_original():
    sim = SimConfig(task="open_box", render=False)
    with MujocoRobot(sim.with_(seed=3)) as a, MujocoRobot(sim) as b:
        a.reset("open_box", 3)
        rng = np.random.default_rng(0)
        for _ in range(40):
            a.send_joint_target(al.clip(al.REST + rng.normal(0, 0.05, al.ACTION_DIM)))
        state = SceneState.from_dict(capture(a).to_dict())  # through plain data, as over the bus
        restore(b, state)
        for _ in range(30):
            cmd = al.clip(al.REST + rng.normal(0, 0.05, al.ACTION_DIM))
            a.send_joint_target(cmd)
            b.send_joint_target(cmd)
        assert np.array_equal(a.read_state().q, b.read_state().q)
        assert a.task_status()["subtasks"] == b.task_status()["subtasks"]


def test_the_process_loop_detects_takes_over_by_http_recovers_and_records(tmp_path):
    store = EpisodeStore(tmp_path / "dagger")
    s = collect_over_processes(None, "hold", "pick_place", [1], store, DaggerConfig(keep_failed=True))
    r = s["results"][0]
    print({k: r.get(k) for k in ("success", "score", "detector_step", "takeover_step", "end")})
    assert s["detector_fires"] == {"stalled": 1} and s["takeovers_engaged"] == 1 and r["takeover_requests"] >= 2
    assert r["end"] == "released" and r["release_http"] == 202 and r["score"] >= 5  # the block at least lifted
    e = store.load(r["stored_index"])
    flags = e.intervention
    k = int(np.argmax(flags))
    assert k == r["takeover_step"] > r["detector_step"] and flags[k:k + flags.sum()].all()  # one block
    assert flags.sum() == r["intervention_steps"] > 100 and not flags[-5:].any()  # handed back to the policy
    steps = np.abs(np.diff(e.action[k - 1:k + flags.sum()], axis=0)) / (al.MAX_RATE * al.CONTROL_DT)
    assert steps.max() <= 1.0 + 1e-4 and r["takeover_step_ratio"] <= 1.0 + 1e-4  # incl. the hand-over A -> B
    sig = load_signals(e)  # the packets of the recovering operator (the holding one is cut off unrecorded)
    # over processes on a loaded machine teleop answers some robot ticks late (CI measured 0.83 of them in time)
    assert sig.has_packet[k + flags.sum() // 2:k + flags.sum()].mean() > 0.5 and not sig.has_packet[~flags].any()
    assert (np.diff(sig.seq[sig.has_packet]) >= 0).all()  # in the order they were sent (the last one may repeat)
    assert (e.meta["generator"], e.meta["seed"], e.meta["task"]) == ("dagger", 1, "pick_place")
