"""Ego camera for data generation: a head-mounted camera that moves like a person's head.

The head looks at the workspace from where a person would stand (``layout.HEAD_HOME``) and wanders: yaw, pitch and
roll offsets are sums of seeded random sinusoids (0.05-0.8 Hz, like natural head motion), scaled so that the mean
cumulative rotation rate over the horizon equals ``mean_rotation_deg_s`` (EgoWild: 15.93 deg/s, paper Sec. I and
Fig. 1). Small translational sway is added. ``render_pair`` renders the ego view and the robot's top view of one
and the same simulator state (the pairs the alignment team trains and evaluates GeoFormer on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.robot_sim.model import names
from services.robot_sim.model.frames import axis_angle_matrix, look_at_matrix, rotation_angle
from services.robot_sim.model.arm import ROBOT_VISUAL_GROUP as ROBOT_GEOM_GROUP
from services.robot_sim.model.layout import HEAD_HOME

EGOWILD_ROTATION_DEG_S = 15.93


def cumulative_rotation_rate(rotations, dt: float) -> float:
    """Mean cumulative rotation per second [deg/s] of a sequence of 3x3 orientations sampled every ``dt`` s.

    The EgoWild head-motion statistic (paper Sec. I / Fig. 1: 15.93 deg/s): the sum of the angles of the relative
    rotations between consecutive frames, divided by the elapsed time.
    """
    rs = list(rotations)
    if len(rs) < 2:
        raise ValueError("need at least two orientations")
    total = sum(rotation_angle(a, b) for a, b in zip(rs[:-1], rs[1:]))
    return float(np.degrees(total) / (dt * (len(rs) - 1)))


@dataclass(frozen=True)
class EgoConfig:
    mean_rotation_deg_s: float = EGOWILD_ROTATION_DEG_S
    horizon_s: float = 30.0  # the rate is calibrated over this horizon (the motion continues past it)
    dt: float = 1.0 / 30.0
    band_hz: tuple[float, float] = (0.05, 0.8)
    components: int = 5  # sinusoids per axis
    axis_weights: tuple[float, float, float] = (1.0, 0.7, 0.3)  # yaw, pitch, roll (people turn more than tilt)
    sway_m: float = 0.015  # head translation amplitude
    eye: tuple[float, float, float] = HEAD_HOME["eye"]
    target: tuple[float, float, float] = HEAD_HOME["target"]

    def __post_init__(self):
        if self.mean_rotation_deg_s < 0 or self.horizon_s <= 0 or self.dt <= 0 or self.components < 1:
            raise ValueError("EgoConfig: rate >= 0, horizon_s > 0, dt > 0 and components >= 1 are required")


class EgoCamera:
    """Seeded head motion; ``pose(t)`` -> (position, 3x3 MuJoCo camera orientation) at time t [s]."""

    def __init__(self, config: EgoConfig = EgoConfig(), seed: int = 0):
        self.config = c = config
        rng = np.random.default_rng(seed)
        self._freq = rng.uniform(*c.band_hz, size=(3, c.components))
        self._phase = rng.uniform(0, 2 * np.pi, size=(3, c.components))
        amp = rng.uniform(0.5, 1.0, size=(3, c.components)) / self._freq  # lower frequencies swing further
        self._amp = amp * np.asarray(c.axis_weights)[:, None]
        self._sway_freq = rng.uniform(0.1, 0.5, size=3)
        self._sway_phase = rng.uniform(0, 2 * np.pi, size=3)
        self._home = look_at_matrix(c.eye, c.target)
        self._scale = 0.0
        if c.mean_rotation_deg_s > 0:
            self._scale = 1e-3
            for _ in range(6):  # the rate is nearly linear in the amplitude: a few fixed-point steps are exact
                self._scale *= c.mean_rotation_deg_s / max(self.measured_rate(), 1e-9)

    def offsets(self, t: float) -> np.ndarray:
        """(yaw, pitch, roll) offsets from the home orientation [rad] at time t."""
        return self._scale * np.sum(self._amp * np.sin(2 * np.pi * self._freq * t + self._phase), axis=1)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        yaw, pitch, roll = self.offsets(t)
        # camera axes: x right, y up, -z forward; yaw about world z, pitch about camera x, roll about camera z
        rot = axis_angle_matrix((0, 0, 1), yaw) @ self._home @ axis_angle_matrix((1, 0, 0), pitch)
        rot = rot @ axis_angle_matrix((0, 0, 1), roll)
        sway = self.config.sway_m * np.sin(2 * np.pi * self._sway_freq * t + self._sway_phase)
        return np.asarray(self.config.eye, float) + sway, rot

    def measured_rate(self, horizon_s: float | None = None) -> float:
        c = self.config
        n = int(round((horizon_s or c.horizon_s) / c.dt)) + 1
        return cumulative_rotation_rate((self.pose(k * c.dt)[1] for k in range(n)), c.dt)

    def view_direction(self, t: float) -> np.ndarray:
        return -self.pose(t)[1][:, 2]


def _posed(ego: EgoCamera, t: float, hide_robot: bool):
    pos, rot = ego.pose(t)
    return {"ego": (names.EGO_CAMERA, pos, rot, (ROBOT_GEOM_GROUP,) if hide_robot else ())}


def render_ego(robot, ego: EgoCamera, t: float, snap=None, hide_robot: bool = False) -> np.ndarray:
    """The scene seen from the head at time t (``robot`` is a MujocoRobot with rendering on).

    ``hide_robot`` leaves the arms and hands out of the picture (a person's view of the same objects).
    """
    return robot.render(posed=_posed(ego, t, hide_robot), snap=snap)["ego"]


def render_pair(robot, ego: EgoCamera, t: float, robot_camera: str = "top",
                hide_robot: bool = False) -> dict[str, np.ndarray]:
    """Ego view and robot view of the same simulator state: {"ego": rgb, robot_camera: rgb}."""
    return robot.render(cameras=(robot_camera,), posed=_posed(ego, t, hide_robot), snap=robot.snapshot())
