"""The runtime on the real MuJoCo backend (in-process, no rendering): observations every tick, chunks tracked by
the PD-controlled arms, episode reset / status on the control thread (releases a takeover, clears the plan)."""

from __future__ import annotations

import numpy as np
import pytest

from robot_runtime import RobotRuntime, RuntimeConfig
from shared import action_layout as al
from shared.hal import EpisodicRobot
from tests.robot_runtime.helpers import ListSink, ManualClock, chunk_for, run_ticks, takeover

mujoco = pytest.importorskip("mujoco")

from services.robot_sim.config import SimConfig  # noqa: E402 (after the mujoco skip)
from services.robot_sim.mujoco_robot import MujocoRobot  # noqa: E402


@pytest.fixture
def sim():
    robot = MujocoRobot(SimConfig(robot_id="r1", render=False, cameras=()))
    with robot:
        sink, clock = ListSink(), ManualClock()
        yield RobotRuntime(robot, RuntimeConfig(robot_id="r1", status_every=1), sink, clock=clock), robot, sink, clock


def test_observation_every_tick_and_a_chunk_is_tracked(sim):
    rt, robot, sink, clock = sim
    run_ticks(rt, clock, 3)
    assert [o.header.seq for o in sink.obs] == [0, 1, 2] and [o.step for o in sink.obs] == [0, 1, 2]
    assert all(o.mode == "idle" and o.instruction == robot.instruction for o in sink.obs)
    start = np.asarray(sink.obs[-1].last_command, np.float64)
    goal = start.copy()
    goal[al.index("right_joint1")] += 0.3
    actions = np.linspace(start, goal, 50).astype(np.float32)
    rt.submit_chunk(chunk_for(rt, sink, actions))
    run_ticks(rt, clock, 60)
    last = sink.obs[-1]
    np.testing.assert_allclose(last.last_command, actions[-1], atol=1e-6)
    assert abs(float(last.q[al.index("right_joint1")]) - float(goal[al.index("right_joint1")])) < 0.05
    assert sink.statuses[-1].active_chunk_seq == 1
    st = robot.read_state()
    np.testing.assert_allclose(last.q, st.q, atol=1e-6)


def test_episode_reset_releases_takeover_and_restarts_steps(sim):
    rt, robot, sink, clock = sim
    assert isinstance(robot, EpisodicRobot)  # declared on the HAL: the runtime checks it, never probes
    rt.submit_takeover(takeover("request"))
    run_ticks(rt, clock, 5)
    assert rt.mux.holder == "op1"
    fut = rt.submit_episode({"op": "reset", "seed": 4})
    run_ticks(rt, clock, 1)
    rep = fut.result(timeout=0)
    assert rep["ok"] and rep["reset"]["seed"] == 4 and rep["step"] == 0
    assert [e.kind for e in sink.events] == ["engaged", "released"] and sink.events[-1].reason == "episode reset"
    assert rt.mux.holder is None and rt.mode == "idle" and sink.obs[-1].step == 0
    fut = rt.submit_episode({"op": "status"})
    run_ticks(rt, clock, 1)
    rep = fut.result(timeout=0)
    assert rep["score"] == 0 and rep["success"] is False and rep["step"] == 1
    bad = rt.submit_episode({"op": "reset", "task": 3})
    run_ticks(rt, clock, 1)
    with pytest.raises(ValueError, match="task: must be a string"):
        bad.result(timeout=0)
