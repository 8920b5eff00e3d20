"""Operator-like variation of a scripted plan: the paper's robot data is teleoperated, so no two demonstrations of
a task take the same path at the same pace. ``vary(waypoints, variation, rng)`` returns a new waypoint list for one
episode of one arm:

  pace       one factor for the whole episode (an operator is quick or careful that day), times a per-waypoint
             jitter on every duration;
  pauses     a short hold, now and then, before a free-space move (the operator looks, then moves);
  offsets    free-space targets (``joint_space`` moves other than ``home``, and retreats) shifted by a few
             centimetres: where the hand carries an object before lowering it, where it retreats to; a hover
             before a descent moves less sideways (``approach_xy_m``: the descent is a straight line from it, and
             into the box a wider approach hits the wall; measured: 2.5 cm failed 2 of 20 open_box take-outs).
             Contact moves (descend, grip, slide, lower) plan from the live scene as before, so the task is solved
             the same way; ``home`` goes back to the episode's start joints exactly (the rest posture).

Seeded by the episode (``np.random.Generator``): the same seed gives the same episode.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from services.robot_sim.tasks.script import Waypoint


@dataclass(frozen=True)
class OperatorVariation:
    pace: tuple[float, float] = (0.85, 1.2)  # episode duration factor, uniform
    duration_jitter: float = 0.15  # per-waypoint duration factor U(1 - j, 1 + j)
    pause_prob: float = 0.2  # chance of a hold before each free-space move
    pause_s: tuple[float, float] = (0.2, 0.8)
    offset_xy_m: float = 0.025  # free-space target offsets, uniform in +-, per axis
    offset_z_m: float = 0.015
    approach_xy_m: float = 0.008  # sideways offset of a hover before a descent

    def __post_init__(self):
        lo, hi = self.pace
        if not 0.0 < lo <= hi:
            raise ValueError(f"pace: expected 0 < low <= high, got {self.pace}")
        if not 0.0 <= self.duration_jitter < 1.0:
            raise ValueError(f"duration_jitter: expected [0, 1), got {self.duration_jitter}")
        if not 0.0 <= self.pause_prob <= 1.0:
            raise ValueError(f"pause_prob: expected [0, 1], got {self.pause_prob}")
        if not 0.0 <= self.pause_s[0] <= self.pause_s[1]:
            raise ValueError(f"pause_s: expected 0 <= low <= high, got {self.pause_s}")
        if min(self.offset_xy_m, self.offset_z_m, self.approach_xy_m) < 0:
            raise ValueError("offset_xy_m / offset_z_m / approach_xy_m: expected >= 0")


NONE = OperatorVariation(pace=(1.0, 1.0), duration_jitter=0.0, pause_prob=0.0, offset_xy_m=0.0, offset_z_m=0.0,
                         approach_xy_m=0.0)


def is_free_space(wp: Waypoint) -> bool:
    """A move through free space whose exact target does not matter to the task (not ``home``)."""
    return (wp.pose is not None and not wp.home and not wp.exact
            and (wp.joint_space or wp.label.endswith("retreat")))


def _offset(pose, delta: np.ndarray):
    def shifted(scene):
        p = pose(scene) if callable(pose) else pose
        return pin.SE3(p.rotation, p.translation + delta)
    return shifted


def vary(waypoints: list[Waypoint], variation: OperatorVariation, rng: np.random.Generator) -> list[Waypoint]:
    """One episode's waypoints: durations paced and jittered, pauses before some free-space moves, free-space
    targets offset. ``NONE`` returns equal waypoints (no draw changes anything)."""
    pace = rng.uniform(*variation.pace)
    j = variation.duration_jitter
    out: list[Waypoint] = []
    for wp in waypoints:
        free = is_free_space(wp)
        if free and rng.random() < variation.pause_prob:
            out.append(Waypoint(float(rng.uniform(*variation.pause_s)), None, None, f"pause_before_{wp.label}"))
        changes = {"duration": wp.duration * pace * rng.uniform(1.0 - j, 1.0 + j)}
        if free:
            xy = variation.approach_xy_m if "hover" in wp.label else variation.offset_xy_m
            delta = rng.uniform(-1.0, 1.0, 3) * np.array([xy, xy, variation.offset_z_m])
            if np.any(delta != 0.0):
                changes["pose"] = _offset(wp.pose, delta)
        out.append(dataclasses.replace(wp, **changes))
    return out
