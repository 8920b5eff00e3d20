"""Scripted arm motions for the expert: waypoints of the palm pose + hand closure, interpolated per tick.

A ``Waypoint``'s pose and hand targets may be callables evaluated on the live scene when the waypoint starts,
so each segment plans from where the objects really are. ``wait_until`` holds a waypoint until a condition on
the scene holds (e.g. the other arm has finished), or its ``timeout`` passes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import pinocchio as pin

# Normalised hand presets (thumb_rotation, thumb_flex, index, middle, ring, pinky).
HAND_OPEN = np.zeros(6)
HAND_THUMB_IN = np.array([0.95, 0.0, 0.0, 0.0, 0.0, 0.0])
HAND_POWER = np.array([0.95, 0.75, 0.9, 0.9, 0.9, 0.9])


def palm_down(yaw: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """Palm facing down (hand x = -z at pitch 0), fingers at heading ``yaw`` and tilted down by ``pitch``.

    The Piper's wrist (joint5 within +-1.22 rad) cannot hold the fingers level near the table; a downward
    pitch of ~35 deg keeps top-down grasps reachable over the whole workspace.
    """
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    z = np.array([cy * cp, sy * cp, -sp])
    x = -np.array([cy * sp, sy * sp, cp])
    return np.stack([x, np.cross(z, x), z], axis=1)


Value = Any  # a value or a callable(scene) -> value


def _eval(v: Value, scene):
    return v(scene) if callable(v) else v


@dataclass
class Waypoint:
    duration: float  # s
    pose: Value = None  # pin.SE3 of the palm at the end, or None to hold
    hand: Value = None  # 6 normalised channels at the end, or None to hold
    label: str = ""
    wait_until: Callable[[Any], bool] | None = None
    timeout: float = 10.0
    joint_space: bool = False  # free-space move: interpolate joints towards the IK of the end pose
    home: bool = False  # joint-space move back to the joints the arm started the plan at (``pose``: their palm pose)
    exact: bool = False  # the target matters to the task (an aimed joint-space move): operator variation leaves it


def interpolate_pose(a: pin.SE3, b: pin.SE3, s: float) -> pin.SE3:
    """Straight line in position, geodesic in rotation."""
    rot = a.rotation @ pin.exp3(s * pin.log3(a.rotation.T @ b.rotation))
    return pin.SE3(rot, a.translation + s * (b.translation - a.translation))


def smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3 - 2 * s)


class ArmScript:
    """Plays a list of waypoints for one arm; ``target(scene, t)`` gives (palm SE3, hand 6) at time t."""

    def __init__(self, waypoints: list[Waypoint], start_pose: pin.SE3, start_hand: np.ndarray):
        self.waypoints = list(waypoints)
        self.index = -1
        self.pose, self.hand = start_pose.copy(), np.asarray(start_hand, float).copy()
        self._from_pose, self._from_hand = self.pose.copy(), self.hand.copy()
        self._to_pose, self._to_hand = self.pose.copy(), self.hand.copy()
        self._t0 = 0.0
        self._s = 0.0

    @property
    def done(self) -> bool:
        return self.index >= len(self.waypoints)

    @property
    def segment(self) -> tuple[int, float, Waypoint | None, pin.SE3]:
        """(index, progress s in [0, 1], waypoint, end pose) of the segment being played."""
        if not 0 <= self.index < len(self.waypoints):
            return self.index, 1.0, None, self.pose
        return self.index, self._s, self.waypoints[self.index], self._to_pose

    @property
    def label(self) -> str:
        return self.waypoints[self.index].label if 0 <= self.index < len(self.waypoints) else "done"

    def _start_next(self, scene, t: float) -> None:
        self.index += 1
        if self.done:
            return
        wp = self.waypoints[self.index]
        self._from_pose, self._from_hand = self.pose.copy(), self.hand.copy()
        scene.current_pose = self.pose.copy()  # plans may build on where this arm is now
        pose, hand = _eval(wp.pose, scene), _eval(wp.hand, scene)
        self._to_pose = self.pose.copy() if pose is None else pose
        self._to_hand = self.hand.copy() if hand is None else np.asarray(hand, float)
        self._t0 = t

    def target(self, scene, t: float) -> tuple[pin.SE3, np.ndarray]:
        if self.index < 0:
            self._start_next(scene, t)
        while not self.done:
            wp = self.waypoints[self.index]
            elapsed = t - self._t0
            if elapsed < wp.duration:
                break
            if wp.wait_until is not None and not wp.wait_until(scene) and elapsed < wp.duration + wp.timeout:
                break
            self.pose, self.hand = self._to_pose.copy(), self._to_hand.copy()
            self._start_next(scene, t)
        if self.done:
            return self.pose, self.hand
        wp = self.waypoints[self.index]
        s = smoothstep((t - self._t0) / max(wp.duration, 1e-6))
        self._s = s
        self.pose = interpolate_pose(self._from_pose, self._to_pose, s)
        self.hand = (1 - s) * self._from_hand + s * self._to_hand
        return self.pose, self.hand
