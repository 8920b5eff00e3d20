"""What a scripted expert's episode looks like from the operator's side (numpy + pinocchio, no simulator).

``ExpertTrajectory.from_episode(episode)`` reads an expert episode from ``shared.episodes`` (source "R": per step
the 24-vector command A_t, or the measured q) and turns each arm's joints into its palm pose by ``robot_model``'s
forward kinematics, the hand commands kept as they are. ``OperatorGeometry`` says where the person stands and
how the controller sits on the hand, so that a trajectory becomes what an XR controller and a glove would send:

    wrist centre x^w = R_track p^palm + o_track            (the tracking frame: a yaw and an offset of the world)
    controller   Q^c = R_track R^palm C,  x^c = x^w - Q^c rho     (rho: the pivot of paper eq. (21), Appendix A)
    fingers      b   = hand_signals(m, calibration)        (the inverse of H_hand, paper eq. (8), Appendix A)

so the retargeter recovers the palm motion with ``RetargetConfig(frame=geometry.robot_frame)`` and the pivot rho
(by ``calibrate_pivot`` on a ``wrist_sweep``, or given). C, the grip, cancels in RelPose (paper eq. (7)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot_model.kinematics import ArmKinematics
from services.teleop.hand import HandCalibration
from shared import action_layout as al
from shared.episodes import Episode

ARM = {"left": al.LEFT_ARM, "right": al.RIGHT_ARM}
HAND = {"left": al.LEFT_HAND, "right": al.RIGHT_HAND}


def hand_signals(m, calibration: HandCalibration) -> np.ndarray:
    """Finger signals b with H_hand(b) = m (least squares when channels share signals), paper eq. (8) inverted."""
    m = np.clip(np.asarray(m, float), 0.0, 1.0)
    lo, hi = np.asarray(calibration.open, float), np.asarray(calibration.closed, float)
    weights = np.zeros((al.D_HAND, calibration.n_signals))
    for c, src in enumerate(calibration.sources):
        weights[c, list(src)] = 1.0 / len(src)
    return np.linalg.lstsq(weights, lo + m * (hi - lo), rcond=None)[0]


@dataclass(frozen=True)
class OperatorGeometry:
    pivot: tuple[float, float, float] = (0.0, -0.02, 0.09)  # rho, controller coordinates [m]
    grip_rpy: tuple[float, float, float] = (0.3, -0.2, 0.1)  # C: the controller on the hand [rad]
    tracking_yaw: float = 0.0  # the tracking frame turned about the world's z [rad]
    tracking_offset: tuple[float, float, float] = (0.0, 0.0, -0.7)  # the world origin in the tracking frame [m]

    @property
    def tracking_rotation(self) -> np.ndarray:
        return pin.rpy.rpyToMatrix(0.0, 0.0, float(self.tracking_yaw))

    @property
    def robot_frame(self) -> np.ndarray:
        """R_a of RelPose (paper eq. (7)): tracking frame -> robot world."""
        return self.tracking_rotation.T

    def controller(self, palm_pos, palm_rot) -> tuple[np.ndarray, np.ndarray]:
        """(x^c, Q^c) of the controller for a palm pose in the robot world."""
        r = self.tracking_rotation
        q_c = r @ np.asarray(palm_rot, float) @ pin.rpy.rpyToMatrix(*self.grip_rpy)
        x_w = r @ np.asarray(palm_pos, float) + np.asarray(self.tracking_offset, float)
        return x_w - q_c @ np.asarray(self.pivot, float), q_c


@dataclass(frozen=True, eq=False)
class ExpertTrajectory:
    """Per side: palm positions (T, 3), rotations (T, 3, 3) and hand commands (T, 6) every ``dt`` seconds."""

    dt: float
    positions: dict[str, np.ndarray]
    rotations: dict[str, np.ndarray]
    hands: dict[str, np.ndarray]

    @property
    def steps(self) -> int:
        return len(self.positions["left"])

    @property
    def duration(self) -> float:
        return (self.steps - 1) * self.dt

    @classmethod
    def from_actions(cls, actions, dt: float = al.CONTROL_DT) -> "ExpertTrajectory":
        a = np.asarray(actions, float)
        if a.ndim != 2 or a.shape[1] != al.ACTION_DIM or len(a) < 2:
            raise ValueError(f"actions: expected shape (T >= 2, {al.ACTION_DIM}), got {a.shape}")
        pos, rot = {}, {}
        for side in al.SIDES:
            kin = ArmKinematics(side)  # palm frame, the one the teleop IK targets
            poses = [kin.fk(q) for q in a[:, ARM[side]]]
            pos[side] = np.array([p.translation for p in poses])
            rot[side] = np.array([p.rotation for p in poses])
        return cls(dt, pos, rot, {s: np.clip(a[:, HAND[s]], 0.0, 1.0) for s in al.SIDES})

    @classmethod
    def from_episode(cls, episode: Episode, column: str = "action", dt: float = al.CONTROL_DT
                     ) -> "ExpertTrajectory":
        """``column``: "action" (the commands the expert sent) or "q" (the joints measured); ``dt``: the step
        interval (the dataset's 1 / fps; the robot's control interval by default)."""
        if episode.source != "R":
            raise ValueError(f"episode.source: expected a robot (expert) episode 'R', got {episode.source!r}")
        if column not in ("action", "q"):
            raise ValueError(f"column: expected 'action' or 'q', got {column!r}")
        return cls.from_actions(getattr(episode, column), dt)

    def at(self, side: str, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(palm position, rotation, hand command) at time ``t`` (interpolated; held past either end)."""
        x = min(max(t / self.dt, 0.0), self.steps - 1.0)
        i = min(int(x), self.steps - 2)
        f = x - i
        p, r, h = self.positions[side], self.rotations[side], self.hands[side]
        rot = r[i] @ pin.exp3(f * pin.log3(r[i].T @ r[i + 1]))
        return p[i] + f * (p[i + 1] - p[i]), rot, h[i] + f * (h[i + 1] - h[i])

    def wrist_sweep(self, duration_s: float = 3.0, amplitude: float = 0.5, dt: float | None = None
                    ) -> "ExpertTrajectory":
        """The calibration motion (paper eq. (21)): each palm kept at its first position while the hand turns
        about two axes (Lissajous, +-``amplitude`` rad), hands as at the start."""
        dt = dt or self.dt
        t = np.arange(int(round(duration_s / dt)) + 1) * dt
        w = amplitude * np.stack([np.sin(2 * np.pi * t / duration_s), np.sin(4 * np.pi * t / duration_s),
                                  0.3 * np.sin(6 * np.pi * t / duration_s)], axis=1)
        turns = np.array([pin.exp3(v) for v in w])
        return ExpertTrajectory(dt, {s: np.repeat(self.positions[s][:1], len(t), 0) for s in al.SIDES},
                                {s: self.rotations[s][0] @ turns for s in al.SIDES},
                                {s: np.repeat(self.hands[s][:1], len(t), 0) for s in al.SIDES})
