"""The HAL contract, exercised through the in-process FakeRobot."""

from __future__ import annotations

import numpy as np
import pytest

from shared import action_layout as al
from shared.hal import RobotInterface
from tests.fakes import FakeRobot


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
