"""Reusable expert moves: top-down power grasp of a bar and placing it (used by both tasks' plans)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.robot_sim.tasks.script import HAND_OPEN, HAND_POWER, HAND_THUMB_IN, Waypoint, palm_down

GRASP_DZ = 0.004  # palm point above the bar's centre at grasp [m]
HOVER_DZ = 0.10
GRASP_PITCH = np.radians(35.0)
ADJUST_DZ = 0.04  # the last aim is made this far above the set-down height, clear of the table [m]
DROP_DZ = 0.006  # the object's bottom above the table when the hand lets go of it [m]


def bar_heading(rot: np.ndarray) -> float:
    """Heading for the fingers: perpendicular to the bar's long (local y) axis, pointing away from the robot."""
    y = rot[:, 1]
    yaw = np.arctan2(y[1], y[0]) - np.pi / 2  # fingers along the bar's local x
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)  # the bar is symmetric: keep |yaw| < 90 deg


def grasp_pose(scene, body: str, dz: float) -> pin.SE3:
    p = scene.pose(body)
    return pin.SE3(palm_down(bar_heading(p.rotation), GRASP_PITCH), p.translation + np.array([0, 0, dz]))


def pick(body: str, lift_to_z: float, prefix: str = "", hover_dz: float = HOVER_DZ,
         preshape=HAND_THUMB_IN) -> list[Waypoint]:
    """Hover, descend with the hand pre-shaped, close a power grasp, lift straight up to ``lift_to_z``."""
    return [
        Waypoint(1.3, lambda s: grasp_pose(s, body, hover_dz), preshape, f"{prefix}hover", joint_space=True),
        Waypoint(0.9, lambda s: grasp_pose(s, body, GRASP_DZ), None, f"{prefix}descend"),
        Waypoint(0.7, None, HAND_POWER, f"{prefix}close"),
        Waypoint(0.2, None, None, f"{prefix}settle"),
        Waypoint(1.0, lambda s: _raised(s, body, lift_to_z), None, f"{prefix}lift"),
    ]


def _raised(scene, body: str, z: float) -> pin.SE3:
    cur = scene.current_pose
    return pin.SE3(cur.rotation, np.array([cur.translation[0], cur.translation[1], z]))


def place(target_xy, rest_z: float, carry_z: float, prefix: str = "", body: str | None = None) -> list[Waypoint]:
    """Carry at ``carry_z`` above ``target_xy`` (callable or value), lower so the bar centre is at ``rest_z``.

    With ``body`` (the object in the hand) the moves aim the *object's* centre at the target, closed loop: over the
    target and again at the end of the descent (``ADJUST_DZ`` above the set-down, clear of the table) the commanded palm
    moves by how far the object's measured centre is from the target, which takes out both the object's offset in
    the grasp and the arm's tracking error under the load; then it sets down straight and lets go; the retreat
    rises straight up (towards the target's xy it dragged the object). The descent is a joint-space move: the
    warm-started Cartesian IK lost the hand's orientation near the table (up to 75 deg) and tipped the toy upright.
    Measured, open_box expert, seeds 0-9 and 100000-100019: aiming the palm, 27/30 solved and the toy ended 2.5-6.8
    cm from the pad centre (mean 4.3, seeds 100000-19; tolerance 4.5); aiming the object, 28/30 and 0.3-4.0 cm
    (mean 2.2)."""
    def xy_of(s):
        return np.asarray(target_xy(s) if callable(target_xy) else target_xy, float)[:2]

    def over(s, z):
        xy = xy_of(s)
        rot = s.current_pose.rotation
        return pin.SE3(rot, np.array([xy[0], xy[1], z]))

    def aimed(z):
        def pose(s):
            cur = s.current_pose
            xy = cur.translation[:2] + (xy_of(s) - s.pose(body).translation[:2])
            return pin.SE3(cur.rotation, np.array([xy[0], xy[1], z]))
        return pose

    low_z = rest_z + GRASP_DZ + DROP_DZ
    if body is None:
        approach = [Waypoint(0.9, lambda s: over(s, low_z), None, f"{prefix}lower")]
    else:
        approach = [Waypoint(0.5, aimed(carry_z), None, f"{prefix}aim"),
                    Waypoint(1.5, aimed(low_z + ADJUST_DZ), None, f"{prefix}lower", joint_space=True,
                             exact=True),
                    Waypoint(0.5, aimed(low_z + ADJUST_DZ), None, f"{prefix}adjust"),
                    Waypoint(0.6, lambda s: _raised(s, body, low_z), None, f"{prefix}set_down")]
    return [
        Waypoint(1.4, lambda s: over(s, carry_z), None, f"{prefix}carry", joint_space=True),
        *approach,
        Waypoint(0.6, None, HAND_THUMB_IN, f"{prefix}release"),
        Waypoint(0.3, None, HAND_OPEN, f"{prefix}open"),
        Waypoint(0.8, lambda s: _raised(s, body, carry_z) if body else over(s, carry_z), None, f"{prefix}retreat"),
    ]
