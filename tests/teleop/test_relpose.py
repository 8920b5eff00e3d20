"""RelPose retargeting, paper eq. (7), Appendix A: the operator's motion since t0, in the world, applied to the
robot's end-effector pose at t0 (hand-computed cases)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.teleop.relpose import rel_pose

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
SRC0 = pin.SE3(pin.exp3(np.array([0.3, -0.2, 0.5])), np.array([0.4, 0.2, 1.1]))  # operator at t0
EE0 = pin.SE3(pin.exp3(np.array([0.0, 2.0, 0.0])), np.array([0.3, 0.27, 0.25]))  # robot palm at t0


def test_eq7_at_t0_the_target_is_the_robot_pose():
    x = rel_pose(SRC0, SRC0, EE0)
    np.testing.assert_array_equal(x.translation, EE0.translation)
    np.testing.assert_allclose(x.rotation, EE0.rotation, atol=1e-15)


def test_eq7_a_translation_moves_the_target_by_the_same_world_vector():
    src = pin.SE3(SRC0.rotation, SRC0.translation + [0.05, -0.02, 0.01])
    x = rel_pose(src, SRC0, EE0)
    np.testing.assert_allclose(x.translation, [0.35, 0.25, 0.26], atol=1e-15)
    np.testing.assert_allclose(x.rotation, EE0.rotation, atol=1e-15)
    np.testing.assert_allclose(rel_pose(src, SRC0, EE0, scale=2.0).translation, [0.4, 0.23, 0.27], atol=1e-15)


def test_eq7_a_wrist_rotation_turns_the_target_in_place_by_the_same_world_rotation():
    turn = pin.exp3(np.array([0.0, 0.0, 0.4]))  # 0.4 rad about world z, wrist centre fixed
    x = rel_pose(pin.SE3(turn @ SRC0.rotation, SRC0.translation), SRC0, EE0)
    np.testing.assert_array_equal(x.translation, EE0.translation)
    np.testing.assert_allclose(x.rotation, turn @ EE0.rotation, atol=1e-14)


def test_eq7_does_not_depend_on_how_the_controller_is_held():
    """A constant controller-to-hand offset C (X^src C at both times) cancels."""
    c = pin.SE3(pin.exp3(np.array([1.0, 0.5, -0.3])), np.zeros(3))
    src = pin.SE3(pin.exp3(np.array([0.1, 0.2, -0.3])) @ SRC0.rotation, SRC0.translation + [0.01, 0.02, 0.03])
    a = rel_pose(src, SRC0, EE0)
    b = rel_pose(src * c, SRC0 * c, EE0)
    np.testing.assert_allclose(a.homogeneous, b.homogeneous, atol=1e-14)


def test_eq7_the_tracking_frame_alignment_maps_operator_axes_to_robot_axes():
    """R_a = Rz(90 deg): the operator's +x (forward in the tracking frame) is the robot's +y."""
    src = pin.SE3(SRC0.rotation, SRC0.translation + [0.1, 0.0, 0.0])
    x = rel_pose(src, SRC0, EE0, frame=RZ90)
    np.testing.assert_allclose(x.translation, EE0.translation + [0.0, 0.1, 0.0], atol=1e-15)
    turn_x = pin.exp3(np.array([0.3, 0.0, 0.0]))  # about the operator's x = about the robot's y
    x = rel_pose(pin.SE3(turn_x @ SRC0.rotation, SRC0.translation), SRC0, EE0, frame=RZ90)
    np.testing.assert_allclose(x.rotation, pin.exp3(np.array([0.0, 0.3, 0.0])) @ EE0.rotation, atol=1e-14)
