"""Ego (head) camera: EgoWild head-motion statistic, seeded, configurable, renders pairs with the top view."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from services.robot_sim.config import SimConfig  # noqa: E402
from services.robot_sim.ego_camera import (  # noqa: E402
    EGOWILD_ROTATION_DEG_S, EgoCamera, EgoConfig, cumulative_rotation_rate, render_ego, render_pair,
)
from services.robot_sim.model.frames import axis_angle_matrix  # noqa: E402
from services.robot_sim.mujoco_robot import MujocoRobot  # noqa: E402


def test_cumulative_rotation_rate_hand_computed():
    """A head turning 10 deg/s about z for 2 s, sampled at 30 Hz: 10 deg/s; turning back and forth counts both."""
    dt = 1 / 30
    turn = [axis_angle_matrix((0, 0, 1), np.radians(10 * k * dt)) for k in range(61)]
    assert cumulative_rotation_rate(turn, dt) == pytest.approx(10.0, rel=1e-9)
    back_forth = turn + turn[::-1][1:]  # 20 deg total over 4 s
    assert cumulative_rotation_rate(back_forth, dt) == pytest.approx(10.0, rel=1e-9)
    with pytest.raises(ValueError):
        cumulative_rotation_rate(turn[:1], dt)


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_default_motion_matches_egowild_rate(seed):
    ego = EgoCamera(seed=seed)
    assert EGOWILD_ROTATION_DEG_S == 15.93
    assert ego.measured_rate() == pytest.approx(15.93, rel=1e-3)
    # past the calibration horizon the statistic stays of the same size
    assert ego.measured_rate(60.0) == pytest.approx(15.93, rel=0.25)


def test_rate_is_configurable_and_zero_means_still():
    assert EgoCamera(EgoConfig(mean_rotation_deg_s=4.19), seed=3).measured_rate() == pytest.approx(4.19, rel=1e-3)
    still = EgoCamera(EgoConfig(mean_rotation_deg_s=0.0), seed=3)
    assert still.measured_rate(2.0) == 0.0
    with pytest.raises(ValueError):
        EgoConfig(mean_rotation_deg_s=-1.0)


def test_seeded_and_keeps_looking_at_the_workspace():
    a, b, c = EgoCamera(seed=4), EgoCamera(seed=4), EgoCamera(seed=5)
    for t in (0.0, 3.3, 17.0):
        np.testing.assert_array_equal(a.pose(t)[1], b.pose(t)[1])
    assert not np.allclose(a.pose(3.3)[1], c.pose(3.3)[1])
    home = EgoCamera(EgoConfig(mean_rotation_deg_s=0.0)).view_direction(0.0)
    worst = max(np.degrees(np.arccos(np.clip(a.view_direction(t) @ home, -1, 1))) for t in np.arange(0, 30, 0.1))
    assert 2.0 < worst < 45.0


def test_render_pair_same_state_ego_and_top():
    ego = EgoCamera(seed=0)
    with MujocoRobot(SimConfig(task="open_box", image_hw=(60, 80))) as robot:
        pair = render_pair(robot, ego, 1.0)
        assert set(pair) == {"ego", "top"}
        assert pair["ego"].shape == pair["top"].shape == (60, 80, 3) and pair["ego"].dtype == np.uint8
        assert not np.array_equal(pair["ego"], pair["top"])
        later = render_ego(robot, ego, 2.0)
        assert np.abs(later.astype(int) - pair["ego"].astype(int)).mean() > 1.0  # the head moved
        no_robot = render_ego(robot, ego, 1.0, hide_robot=True)
        assert np.abs(no_robot.astype(int) - pair["ego"].astype(int)).mean() > 1.0
        assert np.array_equal(robot.read_cameras()["top"], pair["top"])  # the pair's top view is the robot's
