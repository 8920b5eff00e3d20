"""Anchored Delta-Cmd, paper eq. (20), Appendix A: by hand for the hand rule, and through the Retargeter: the
command equals the robot's exactly at t_take and then follows the operator's relative motion."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.teleop.anchored import anchored_delta_cmd
from services.teleop.poses import SideInput
from services.teleop.retarget import Retargeter
from shared import action_layout as al

Q_ARM = np.array([0.0, 1.2, -1.0, 0.0, 0.6, 0.0])


def test_eq20_hand_rule_by_hand():
    # 0.3 + (0.7 - 0.5) = 0.5; 0.9 + (1.0 - 0.6) = 1.3 -> clipped to 1; 0.1 + (0.0 - 0.4) = -0.3 -> 0
    m = anchored_delta_cmd([0.3, 0.9, 0.1], [0.7, 1.0, 0.0], [0.5, 0.6, 0.4], 0.0, 1.0)
    np.testing.assert_allclose(m, [0.5, 1.0, 0.0], atol=1e-15)
    # at t_take the operator's change is zero: the robot command, bit for bit
    m_rob = np.array([0.123456789, 0.5, 0.987654321])
    assert np.array_equal(anchored_delta_cmd(m_rob, [0.9, 0.2, 0.4], [0.9, 0.2, 0.4]), m_rob)


def _inputs(dx=0.0, fingers=0.2, turn=0.0):
    rot = pin.exp3(np.array([0.0, 0.0, turn]))
    return {"left": SideInput([0.4 + dx, 0.2, 1.0], rot, np.full(6, fingers)),
            "right": SideInput([0.4, -0.2, 1.0], np.eye(3), np.full(6, fingers))}


@pytest.fixture()
def robot_command():
    q = al.REST.copy()
    q[al.LEFT_ARM], q[al.RIGHT_ARM] = Q_ARM + [0.1, 0.0, 0.0, 0.05, 0.0, 0.2], Q_ARM
    q[al.LEFT_HAND] = [0.1, 0.4, 0.7, 0.7, 0.65, 0.6]  # the policy was mid-grasp
    q[al.RIGHT_HAND] = 0.3
    return q


def test_eq20_takeover_command_is_the_robot_command_exactly(robot_command):
    r = Retargeter()
    r.start(al.REST.copy(), _inputs())  # the operator's preview ran from another pose
    for i in range(5):
        r.step(_inputs(dx=0.002 * i, fingers=0.9))  # operator's hand far from the robot's (0.9 vs 0.1..0.7)
    out = r.take_over(robot_command, _inputs(dx=0.008, fingers=0.9))
    assert np.array_equal(out.action, robot_command)
    assert all(a.status == "converged" and a.iterations == 0 for a in out.ik.arms.values())


def test_eq20_after_takeover_only_relative_motion_moves_the_command(robot_command):
    r = Retargeter()
    r.start(al.REST.copy(), _inputs())
    r.take_over(robot_command, _inputs(fingers=0.9))
    ee_take = r.ik.fk("left", robot_command[al.LEFT_ARM]).translation
    for _ in range(200):  # hold the new input until the filter has settled (EMA, rate limits)
        out = r.step(_inputs(dx=0.03, fingers=0.8))
    a = out.action
    # hands: robot command + (H(0.8) - H(0.9)) = command - 0.1, clipped at 0
    np.testing.assert_allclose(a[al.LEFT_HAND], [0.0, 0.3, 0.6, 0.6, 0.55, 0.5], atol=1e-12)
    np.testing.assert_allclose(a[al.RIGHT_HAND], [0.2] * 6, atol=1e-12)
    # left arm: palm moved +3 cm in x from where the robot's command had it (within the IK tolerance)
    ee = r.ik.fk("left", a[al.LEFT_ARM]).translation
    np.testing.assert_allclose(ee - ee_take, [0.03, 0.0, 0.0], atol=r.config.ik.solver.pos_tol)
    # right arm: the operator did not move it, the command did not change
    np.testing.assert_array_equal(a[al.RIGHT_ARM], robot_command[al.RIGHT_ARM])
