"""Dual-arm IK for teleop: H_arm(b^wrist) := IK(X*), paper eq. (8), Appendix A, with the command safety of the
"Pose filtering and command safety" paragraph (eq. (22)'s section).

Each arm is solved with ``robot_model``'s Pinocchio IK (``ArmKinematics.solve``, the same model and solver the
scripted expert uses), initialised from the previous command, inside the box

    max(q_min, q_prev - qdot_max Δt) <= q <= min(q_max, q_prev + qdot_max Δt)     (joint and joint-rate limits).

The residual check: a solution farther from the target than ``hold_pos_err`` / ``hold_rot_err`` is not sent as
is. If the target is reachable without the rate box by a configuration near the previous command (within
``max_reconfigure`` rad per joint), the arm is only behind: the rate-limited solution is sent (``rate_limited``).
Otherwise (out of reach, or only reachable by swinging to another IK branch) the arm holds its previous command
instead of jumping (``held``, with the reason). The upstream pose filter bounds how far the target moves per
interval, so being behind is rare.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Mapping

import numpy as np
import pinocchio as pin

from robot_model.kinematics import ArmKinematics, IKParams, IKSolution
from shared import action_layout as al

Status = Literal["converged", "tracking", "rate_limited", "held"]
ARM_SLICE = {"left": al.LEFT_ARM, "right": al.RIGHT_ARM}


@dataclass(frozen=True)
class IKConfig:
    dt: float = 1.0 / 90.0  # s between commands (the operator-input interval)
    max_joint_rate: float = al.ARM_MAX_RATE  # rad/s per joint
    hold_pos_err: float = 0.015  # m: a residual above this holds the previous command
    hold_rot_err: float = 0.15  # rad
    max_reconfigure: float = 0.6  # rad per joint: how far a rate-limited arm may be from the solution it heads to
    solver: IKParams = field(default_factory=lambda: IKParams(max_iters=20))

    def __post_init__(self):
        for name in ("dt", "max_joint_rate", "hold_pos_err", "hold_rot_err", "max_reconfigure"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class ArmIKResult:
    """One arm's command: ``q`` is what to send (the previous command when held)."""

    side: str
    q: np.ndarray  # (6,) rad
    status: Status  # converged: solver tolerance; tracking: hold thresholds; rate_limited: behind; held
    pos_err: float  # m, residual of the solution the solver found (also when held)
    rot_err: float  # rad
    iterations: int
    reason: str = ""  # why it held

    @property
    def held(self) -> bool:
        return self.status == "held"


@dataclass(frozen=True)
class DualIKResult:
    arms: dict[str, ArmIKResult]

    @property
    def held(self) -> tuple[str, ...]:
        """The sides that held their previous command."""
        return tuple(s for s, r in self.arms.items() if r.held)

    def write_into(self, action: np.ndarray) -> np.ndarray:
        """Put each arm's 6 joints into its slice of a 24-vector A_t (paper eq. (6)); returns ``action``."""
        for side, r in self.arms.items():
            action[ARM_SLICE[side]] = r.q
        return action


class DualArmIK:
    """IK of both arms on the ``robot_model`` kinematics (palm frame), one ``ArmKinematics`` per side."""

    def __init__(self, config: IKConfig = IKConfig(), frame: str = "palm"):
        self.config = config
        self.kin = {side: ArmKinematics(side, frame, config.solver) for side in al.SIDES}

    def fk(self, side: str, q_arm) -> pin.SE3:
        return self.kin[side].fk(q_arm)

    def solve_arm(self, side: str, target: pin.SE3 | None, q_prev) -> ArmIKResult:
        """One arm from its previous command ``q_prev`` (6,); ``target=None`` (side untracked) holds."""
        kin, c = self.kin[side], self.config
        q_prev = np.clip(np.asarray(q_prev, float), kin.lower, kin.upper)
        if target is None:
            return ArmIKResult(side, q_prev, "held", np.nan, np.nan, 0, "no target: side not tracked")
        step = c.max_joint_rate * c.dt
        sol = kin.solve(target, q_prev, q_prev - step, q_prev + step)
        if sol.converged:
            return ArmIKResult(side, sol.q, "converged", sol.pos_err, sol.rot_err, sol.iterations)
        if self._close_enough(sol):
            return ArmIKResult(side, sol.q, "tracking", sol.pos_err, sol.rot_err, sol.iterations)
        free = kin.solve(target, q_prev)  # without the rate box: is the target reachable near here at all?
        if self._close_enough(free):
            swing = float(np.max(np.abs(free.q - q_prev)))
            if swing <= c.max_reconfigure:
                return ArmIKResult(side, sol.q, "rate_limited", sol.pos_err, sol.rot_err, sol.iterations)
            why = (f"IK solution {swing:.3g} rad from the previous command (above {c.max_reconfigure:.3g} rad): "
                   "would swing the arm")
        else:
            why = (f"IK residual {free.pos_err:.3g} m / {free.rot_err:.3g} rad above {c.hold_pos_err:.3g} m / "
                   f"{c.hold_rot_err:.3g} rad: target out of reach")
        return ArmIKResult(side, q_prev, "held", sol.pos_err, sol.rot_err, sol.iterations, why)

    def _close_enough(self, sol: IKSolution) -> bool:
        c = self.config
        return sol.converged or (sol.pos_err <= c.hold_pos_err and sol.rot_err <= c.hold_rot_err)

    def solve(self, targets: Mapping[str, pin.SE3 | None], q_prev) -> DualIKResult:
        """Both arms: ``targets`` per side (None holds that side), ``q_prev`` the previous 24-vector command."""
        q_prev = np.asarray(q_prev, float)
        if q_prev.shape != (al.ACTION_DIM,):
            raise ValueError(f"q_prev: expected shape ({al.ACTION_DIM},), got {q_prev.shape}")
        return DualIKResult({side: self.solve_arm(side, targets.get(side), q_prev[ARM_SLICE[side]])
                             for side in al.SIDES})
