"""Expert plan for open_box: the left hand grips the lid's handle and slides the lid open along its rails; then
the right hand picks the toy out of the box and puts it on the pad. Planned from a scene whose lid is already open
(a DAgger recovery after the policy opened it), the left hand only lets go and goes home, so the right starts at
once: the full lid sequence there kept the right arm still for 6.5 s, and those still ticks became training labels
for the take-out."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.robot_sim.tasks.grasp import GRASP_DZ, GRASP_PITCH, bar_heading, pick, place
from services.robot_sim.tasks.open_box import HANDLE_Z, LID_OPEN_M, LID_TRAVEL, TOY_HALF, WALL_H
from services.robot_sim.tasks.script import HAND_OPEN, HAND_POWER, HAND_THUMB_IN, Waypoint, palm_down

PULL_M = LID_TRAVEL - 0.015  # stop just short of the rail's end
# The right hand comes down into the box with its fingers a little curled (thumb in, thumb flex half the fingers').
# With them straight (HAND_THUMB_IN) the middle finger's tip hung over the back wall's rim: traced, the expert's hand
# rested on it for 18 ticks on seed 100000 before sliding in, and with operator variation it stayed there (the arm
# 6-8 cm short of its command, the grasp closing on nothing) on 3 of seeds 200000-200023 -- 20/24 solved, 44/48 over
# 200000-200047; the policies trained on it failed the same way. Fingers at 0.1, 0.2, 0.3: 24/24 each (0.3: 48/48,
# 0.25: 47/48, its miss a placement), never held on the rim; at 0.4 13/24 and at 0.5 2/24 (the fingertips land on
# the toy's top). 0.2 is the middle of the range that works.
TOY_PRESHAPE = np.array([0.95, 0.1, 0.2, 0.2, 0.2, 0.2])
CARRY_Z = 0.20
HELD = "toy"  # the body the right hand carries and the place moves aim at the pad


def handle_grasp(scene, dz: float) -> pin.SE3:
    lid = scene.pose("lid")
    handle = lid * pin.SE3(np.eye(3), np.array([0.0, 0.0, HANDLE_Z]))
    rot = palm_down(bar_heading(handle.rotation), GRASP_PITCH)
    return pin.SE3(rot, handle.translation + np.array([0.0, 0.0, dz]))


def _shift(dx=0.0, dy=0.0, dz=0.0):
    def pose(scene):
        cur = scene.current_pose
        return pin.SE3(cur.rotation, cur.translation + np.array([dx, dy, dz]))
    return pose


def _pull(scene) -> pin.SE3:
    """The grip moved along the rails by what is left of the lid's travel."""
    left = PULL_M - scene.task.lid_opening(scene.robot.data)
    return _shift(dy=max(left, 0.0))(scene)


def _fixed(pose: pin.SE3):
    return lambda scene: pose


def _lid_is_open(scene) -> bool:
    return scene.task.lid_opening(scene.robot.data) > LID_OPEN_M


def plan(scene, starts) -> dict:
    left = _let_go(starts) if _lid_is_open(scene) else [*_open_lid(), *_let_go(starts)]  # open: only let go
    lid_open = lambda s: _lid_is_open(s) and s.label("left") in ("retreat", "home", "done")  # noqa: E731
    right = [
        Waypoint(0.5, None, None, "wait_for_lid", wait_until=lid_open, timeout=20.0),
        *pick("toy", lift_to_z=WALL_H + TOY_HALF[2] + 0.12, hover_dz=0.15, preshape=TOY_PRESHAPE),
        *place(lambda s: s.task.pad_xy(s.robot.data), TOY_HALF[2], CARRY_Z, body=HELD),
        Waypoint(1.2, _fixed(starts["right"][0]), HAND_OPEN, "home", joint_space=True, home=True),
    ]
    return {"left": left, "right": right}


def _open_lid() -> list[Waypoint]:
    return [
        Waypoint(1.3, lambda s: handle_grasp(s, 0.10), HAND_THUMB_IN, "hover_handle", joint_space=True),
        Waypoint(0.9, lambda s: handle_grasp(s, GRASP_DZ), None, "descend_handle"),
        Waypoint(0.7, None, HAND_POWER, "grip_handle"),
        Waypoint(0.2, None, None, "settle"),
        Waypoint(2.0, _pull, None, "slide_lid"),
    ]


def _let_go(starts) -> list[Waypoint]:
    """Release the handle (harmless when the hand holds nothing), rise, go home."""
    return [
        Waypoint(0.5, None, HAND_THUMB_IN, "release_lid"),
        Waypoint(0.3, None, HAND_OPEN, "open_hand"),
        Waypoint(0.7, _shift(dz=0.08), None, "retreat"),
        Waypoint(1.5, _fixed(starts["left"][0]), None, "home", joint_space=True, home=True),
    ]
