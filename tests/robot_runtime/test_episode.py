"""Episode requests through the runtime: only a ``shared.hal.EpisodicRobot`` resets (the capability is declared on
the HAL, not probed); a reset releases a takeover, drops the plan and restarts the step count; bad requests name
the field."""

from __future__ import annotations

import numpy as np
import pytest

from robot_runtime import RobotRuntime, RuntimeConfig, parse_request
from shared import action_layout as al
from tests.fakes import FakeEpisodicRobot, FakeRobot
from tests.robot_runtime.helpers import ListSink, ManualClock, chunk_for, make_runtime, ramp, run_ticks, takeover


class DuckResetRobot(FakeRobot):
    """Has reset / task_status methods but does not declare EpisodicRobot: still not episodic."""

    def reset(self, task=None, seed=None) -> dict:
        raise AssertionError("the runtime must not call reset() on a robot that is not an EpisodicRobot")

    def task_status(self) -> dict:
        raise AssertionError("the runtime must not call task_status() on a robot that is not an EpisodicRobot")


def _ask(rt, clock, req):
    fut = rt.submit_episode(req)
    run_ticks(rt, clock, 1)
    return fut


@pytest.mark.parametrize("robot", [FakeRobot("r1", alpha=1.0), DuckResetRobot("r1", alpha=1.0)],
                         ids=["plain", "duck-typed-reset"])
def test_a_robot_that_is_not_episodic_answers_reset_with_a_clear_error(robot):
    rt, robot, sink, clock = make_runtime(robot)
    run_ticks(rt, clock, 2)
    with pytest.raises(RuntimeError, match=rf"{type(robot).__name__} is not episodic"):
        _ask(rt, clock, {"op": "reset", "seed": 1}).result(timeout=0)
    rep = _ask(rt, clock, {"op": "status"}).result(timeout=0)
    assert rep == {"ok": True, "instruction": "", "tick": 3, "step": 3, "mode": "idle"}  # before tick 3 runs
    assert all(o.instruction == "" for o in sink.obs) and rt.counters["episode_resets"] == 0


def test_reset_on_an_episodic_robot_releases_takeover_drops_the_plan_and_restarts_steps():
    rt, robot, sink, clock = make_runtime(FakeEpisodicRobot("r1", alpha=1.0), status_every=1)
    run_ticks(rt, clock, 2)
    rt.submit_chunk(chunk_for(rt, sink, ramp(50, step=0.01)))
    run_ticks(rt, clock, 3)
    assert rt.mode == "policy" and rt.executor.active_seq == 1
    rt.submit_takeover(takeover("request"))
    run_ticks(rt, clock, 1)
    assert rt.mux.holder == "op1"
    rep = _ask(rt, clock, {"op": "reset", "task": "stack", "seed": 9}).result(timeout=0)
    assert rep["ok"] and rep["reset"] == {"task": "stack", "seed": 9, "instruction": "do the stack task"}
    assert type(rep["reset"]["seed"]) is int and type(rep["score"]) is float  # numpy values made plain
    assert rep["instruction"] == "do the stack task" and rep["step"] == 0 and rep["mode"] == "idle"
    assert [e.kind for e in sink.events] == ["engaged", "released"] and sink.events[-1].reason == "episode reset"
    assert rt.mux.holder is None and rt.executor.active_seq is None and rt.counters["episode_resets"] == 1
    np.testing.assert_allclose(robot.sent[-1], al.REST)  # restarts from the reset pose, not the old plan
    assert sink.obs[-1].step == 0 and sink.obs[-1].instruction == "do the stack task"
    rep = _ask(rt, clock, {"op": "status"}).result(timeout=0)
    assert rep["score"] == 1.0 and rep["success"] is False and rep["seed"] == 9 and rep["step"] == 1


def test_reset_episode_is_a_runtime_method():
    rt, robot, sink, clock = make_runtime(FakeEpisodicRobot("r1", alpha=1.0))
    run_ticks(rt, clock, 3)
    assert rt.reset_episode(seed=5)["seed"] == 5 and robot.resets == 1 and rt.episode_step == 0
    assert rt.episode_status()["seed"] == 5 and rt.instruction == "do the reach task"


@pytest.mark.parametrize("req, field", [
    ({"op": "jump"}, "op: unknown 'jump'; valid: reset, status"),
    ({"op": "reset", "task": 3}, "task: must be a string or null"),
    ({"op": "reset", "seed": "x"}, "seed: must be an integer or null"),
    ({"op": "reset", "seed": True}, "seed: must be an integer or null"),
])
def test_bad_requests_name_the_field(req, field):
    with pytest.raises(ValueError, match=field.replace("(", r"\(")):
        parse_request(req)
    rt, robot, sink, clock = make_runtime(FakeEpisodicRobot("r1", alpha=1.0))
    with pytest.raises(ValueError, match="^" + field.split(";")[0]):
        _ask(rt, clock, req).result(timeout=0)
    assert robot.resets == 0


def test_status_is_the_default_op():
    assert parse_request({}).op == "status"


def test_a_chunk_from_before_the_reset_is_rejected_and_one_from_after_is_accepted():
    rt, robot, sink, clock = make_runtime(FakeEpisodicRobot("r1", alpha=1.0))
    run_ticks(rt, clock, 3)
    stale = chunk_for(rt, sink, ramp(50, step=0.01), seq=1)  # in flight while the reset runs
    _ask(rt, clock, {"op": "reset", "seed": 2})
    rt.submit_chunk(stale)
    run_ticks(rt, clock, 1)
    assert rt.counters["chunks_pre_reset"] == 1 and rt.counters["chunks_accepted"] == 0
    assert rt.executor.active_seq is None and rt.mode == "idle"
    np.testing.assert_allclose(robot.sent[-1], al.REST)  # nothing of the old episode's plan ran
    rt.submit_chunk(chunk_for(rt, sink, ramp(50, step=0.01), seq=2))  # from the reset tick's observation on
    run_ticks(rt, clock, 1)
    assert rt.counters["chunks_accepted"] == 1 and rt.executor.active_seq == 2 and rt.mode == "policy"


def test_an_unknown_observation_before_the_reset_is_judged_by_its_stamp():
    rt, robot, sink, clock = make_runtime(FakeEpisodicRobot("r1", alpha=1.0), obs_history=1)
    run_ticks(rt, clock, 3)
    old = sink.obs[0]  # forgotten (history 1): only its wall stamp says it predates the reset
    _ask(rt, clock, {"op": "reset", "seed": 2})
    rt.submit_chunk(chunk_for(rt, sink, ramp(50), seq=1, obs=old))
    run_ticks(rt, clock, 1)
    assert rt.counters["chunks_pre_reset"] == 1 and rt.counters["chunk_obs_unknown"] == 0


def _with_frames(frames: dict, **cfg):
    """A runtime whose frames are ``frames`` and whose reset empties them (what FrameGrabber.invalidate does)."""
    robot = FakeEpisodicRobot("r1", alpha=1.0)
    robot.connect()
    sink, clock = ListSink(), ManualClock()
    rt = RobotRuntime(robot, RuntimeConfig(robot_id="r1", **cfg), sink, clock=clock, frames=lambda: dict(frames),
                      on_reset=frames.clear)
    return rt, sink, clock


def test_after_a_reset_no_observation_goes_out_until_new_frames_exist():
    frames = {"top": np.zeros((4, 4, 3), np.uint8)}
    rt, sink, clock = _with_frames(frames)
    run_ticks(rt, clock, 2)
    _ask(rt, clock, {"op": "reset", "seed": 1})
    run_ticks(rt, clock, 2)
    assert len(sink.obs) == 2 and rt.counters["obs_held_for_frames"] == 3  # reset tick + 2
    frames["top"] = np.ones((4, 4, 3), np.uint8)  # the grabber rendered the new scene
    run_ticks(rt, clock, 1)
    assert len(sink.obs) == 3 and sink.obs[-1].step == 3 and sink.obs[-1].images["top"].max() == 1


def test_observations_resume_without_images_when_no_frame_comes_after_a_reset():
    frames = {"top": np.zeros((4, 4, 3), np.uint8)}
    rt, sink, clock = _with_frames(frames, reset_frames_wait=5)
    run_ticks(rt, clock, 1)
    _ask(rt, clock, {"op": "reset", "seed": 1})  # the renderer never delivers again
    run_ticks(rt, clock, 6)
    assert rt.counters["obs_held_for_frames"] == 5 and len(sink.obs) == 3  # held 5 ticks, then published anyway
    assert sink.obs[-1].images == {} and sink.obs[-1].step == 6
