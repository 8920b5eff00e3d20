"""Reusable expert moves: top-down power grasp of a bar and placing it (used by both tasks' plans)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.robot_sim.tasks.script import HAND_OPEN, HAND_POWER, HAND_THUMB_IN, Waypoint, palm_down

GRASP_DZ = 0.004  # palm point above the bar's centre at grasp [m]
HOVER_DZ = 0.10
GRASP_PITCH = np.radians(35.0)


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


def place(target_xy, rest_z: float, carry_z: float, prefix: str = "") -> list[Waypoint]:
    """Carry at ``carry_z`` above ``target_xy`` (callable or value), lower so the bar centre is at ``rest_z``."""
    def over(s, z):
        xy = target_xy(s) if callable(target_xy) else target_xy
        rot = s.current_pose.rotation
        return pin.SE3(rot, np.array([xy[0], xy[1], z]))

    return [
        Waypoint(1.4, lambda s: over(s, carry_z), None, f"{prefix}carry", joint_space=True),
        Waypoint(0.9, lambda s: over(s, rest_z + GRASP_DZ + 0.006), None, f"{prefix}lower"),
        Waypoint(0.6, None, HAND_THUMB_IN, f"{prefix}release"),
        Waypoint(0.3, None, HAND_OPEN, f"{prefix}open"),
        Waypoint(0.8, lambda s: over(s, carry_z), None, f"{prefix}retreat"),
    ]
