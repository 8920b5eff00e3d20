"""Helpers for the robot runtime tests: an in-memory sink, a manual clock, message builders."""

from __future__ import annotations

import numpy as np

from robot_runtime import RobotRuntime, RuntimeConfig
from shared import action_layout as al
from shared.messages import ActionChunk, JointCommand, TakeoverEvent
from tests.fakes import FakeRobot

DT = al.CONTROL_DT


class ListSink:
    def __init__(self) -> None:
        self.obs, self.statuses, self.events = [], [], []

    def observation(self, msg) -> None:
        self.obs.append(msg)

    def status(self, msg) -> None:
        self.statuses.append(msg)

    def takeover(self, msg) -> None:
        self.events.append(msg)


class ManualClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def make_runtime(robot: FakeRobot | None = None, **cfg) -> tuple[RobotRuntime, FakeRobot, ListSink, ManualClock]:
    """A runtime for robot ``r1`` (a connected FakeRobot that tracks each command exactly unless given)."""
    robot = robot or FakeRobot("r1", alpha=1.0)
    robot.connect()
    sink, clock = ListSink(), ManualClock()
    rt = RobotRuntime(robot, RuntimeConfig(robot_id="r1", **cfg), sink, clock=clock)
    return rt, robot, sink, clock


def run_ticks(rt: RobotRuntime, clock: ManualClock, n: int) -> None:
    for _ in range(n):
        rt.tick()
        clock.t += DT


def chunk_for(rt: RobotRuntime, sink: ListSink, actions: np.ndarray, seq: int = 1, obs=None) -> ActionChunk:
    """A chunk computed from the newest observation the runtime published (or ``obs``)."""
    obs = obs or sink.obs[-1]
    return ActionChunk.create(seq=seq, source="test-policy", robot_id="r1", obs_seq=obs.header.seq,
                              obs_stamp_ns=obs.header.stamp_ns, actions=np.asarray(actions, np.float32))


def ramp(h: int, start: np.ndarray | None = None, step: float = 0.001) -> np.ndarray:
    """(h, 24) actions moving every channel slowly (well inside rate limits) from ``start``."""
    start = al.REST if start is None else start
    return (start[None, :] + step * np.arange(1, h + 1)[:, None] * np.ones(al.ACTION_DIM)).astype(np.float32)


def teleop(q, seq: int = 0) -> JointCommand:
    return JointCommand.create(seq=seq, source="test-teleop", robot_id="r1", q_target=np.asarray(q, np.float32))


def takeover(kind: str, operator: str = "op1", seq: int = 0) -> TakeoverEvent:
    return TakeoverEvent.create(seq=seq, source="test-teleop", robot_id="r1", kind=kind, operator_id=operator)
