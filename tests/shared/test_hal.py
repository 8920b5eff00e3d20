"""The HAL contract, exercised through the in-process FakeRobot and FakeEpisodicRobot."""

from __future__ import annotations

import numpy as np
import pytest

from shared import action_layout as al
from shared.hal import EpisodicRobot, RobotInterface
from tests.fakes import FakeEpisodicRobot, FakeRobot


def test_send_returns_what_was_really_sent_after_clipping():
    with FakeRobot() as robot:
        target = np.full(24, 5.0)
        sent = robot.send_joint_target(target)
        np.testing.assert_allclose(sent, al.UPPER)
        np.testing.assert_allclose(robot.read_state().last_command, al.UPPER)
        assert al.within_limits(robot.read_state().q)


def test_bad_targets_raise_and_send_nothing():
    with FakeRobot() as robot:
        with pytest.raises(ValueError, match="shape"):
            robot.send_joint_target(np.zeros(23))
        bad = np.zeros(24)
        bad[7] = np.nan
        with pytest.raises(ValueError, match=r"non-finite values at \[7\]"):
            robot.send_joint_target(bad)
        assert robot.sent == []
    with pytest.raises(RuntimeError, match="before connect"):
        robot.send_joint_target(np.zeros(24))


def test_description_and_cameras():
    robot = FakeRobot(cameras=("top", "wrist_left", "wrist_right"))
    assert robot.joint_names() == al.NAMES and robot.control_dt == pytest.approx(1 / 30)
    lim = robot.joint_limits()
    np.testing.assert_array_equal(lim.lower, al.LOWER)
    with robot:
        frames = robot.read_cameras()
        assert set(frames) == {"top", "wrist_left", "wrist_right"}
        assert all(f.dtype == np.uint8 and f.shape == (24, 32, 3) for f in frames.values())
    assert not robot.is_connected


def test_the_interface_is_abstract():
    with pytest.raises(TypeError):
        RobotInterface()


def test_episodes_are_a_declared_capability():
    assert not isinstance(FakeRobot(), EpisodicRobot)
    robot = FakeEpisodicRobot(task="stack")
    assert isinstance(robot, EpisodicRobot) and isinstance(robot, RobotInterface)
    with robot:
        robot.send_joint_target(al.REST + 0.01)
        assert robot.task_status()["score"] == 1
        info = robot.reset(seed=3)
        assert info["seed"] == 3 and info["instruction"] == robot.instruction == "do the stack task"
        np.testing.assert_allclose(robot.read_state().q, al.REST)
        assert robot.task_status()["score"] == 0


def test_an_episodic_robot_must_implement_reset_status_and_instruction():
    class Partial(FakeRobot, EpisodicRobot):
        def reset(self, task=None, seed=None) -> dict:
            return {}

    with pytest.raises(TypeError, match="instruction|task_status"):
        Partial()
    with pytest.raises(TypeError):
        EpisodicRobot()
