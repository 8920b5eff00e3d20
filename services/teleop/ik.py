"""Dual-arm IK for teleop: H_arm(b^wrist) := IK(X*), paper eq. (8), Appendix A, with the command safety of the
"Pose filtering and command safety" paragraph (eq. (22)'s section).

Each arm is solved with ``robot_model``'s Pinocchio IK (``ArmKinematics.solve``, the same model and solver the
scripted expert uses), initialised from the previous command, inside the box

    max(q_min, q_prev - qdot_max Δt) <= q <= min(q_max, q_prev + qdot_max Δt)     (joint and joint-rate limits).

The residual check: a solution farther from the target than ``hold_pos_err`` / ``hold_rot_err`` is not sent as
is. The IK then solves without the rate box, from the solution it was heading to (the arm's *goal*: the last
unboxed solution, or the previous command after ``reset``). If that reaches the target and stays on the same IK
branch, the arm is only behind: it steps toward the new
goal at the joint-rate limit (``rate_limited``). Same branch: no joint more than ``max_reconfigure`` from the old goal,
and the straight joint path between them keeps the palm within ``max_sweep`` of the straight line between its two
positions. Near the wrist singularity (joint 5 ~ 0) a small turn of the hand needs joints 4 and 6 to counter-rotate
by a radian while the palm stays put: that is the same branch; an elbow or shoulder flip sweeps the palm away, and keeps chasing it on the next samples even when the goal is far
from the command by then. Otherwise (out of reach, or only reachable by swinging to another IK branch) the arm
holds its previous command instead of jumping (``held``, with the reason); the goal is kept, so an arm that held
goes on once the target returns near its branch. ``reset()`` forgets the goals (at every re-anchoring).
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
    max_reconfigure: float = 1.5  # rad per joint: how far a new unboxed solution may be from the goal it replaces
    max_sweep: float = 0.02  # m: how far the palm may leave its straight line on the joint path between them
    solver: IKParams = field(default_factory=lambda: IKParams(max_iters=20))
    free_solver: IKParams = field(default_factory=IKParams)  # the unboxed solve (more iterations: it may be far)

    def __post_init__(self):
        for name in ("dt", "max_joint_rate", "hold_pos_err", "hold_rot_err", "max_reconfigure", "max_sweep"):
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
        self._goal: dict[str, np.ndarray | None] = {side: None for side in al.SIDES}

    def reset(self) -> None:
        """Forget the goals of both arms (the next behind-the-target solve starts from the command)."""
        self._goal = {side: None for side in al.SIDES}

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
        if self._close_enough(sol):
            self._goal[side] = sol.q
            return ArmIKResult(side, sol.q, "converged" if sol.converged else "tracking", sol.pos_err, sol.rot_err,
                               sol.iterations)
        goal = q_prev if self._goal[side] is None else self._goal[side]
        free = kin.solve(target, goal, params=c.free_solver)  # without the rate box: reachable on this branch?
        if self._close_enough(free):
            swing, sweep = float(np.max(np.abs(free.q - goal))), self.sweep(side, goal, free.q)
            if swing <= c.max_reconfigure and sweep <= c.max_sweep:
                self._goal[side] = free.q
                q = q_prev + np.clip(free.q - q_prev, -step, step)  # toward it at the joint-rate limit
                return ArmIKResult(side, q, "rate_limited", sol.pos_err, sol.rot_err, sol.iterations)
            why = (f"IK solution {swing:.3g} rad from the arm's goal (limit {c.max_reconfigure:.3g} rad), palm "
                   f"sweep {sweep:.3g} m on the way (limit {c.max_sweep:.3g} m): would swing the arm")
        else:
            why = (f"IK residual {free.pos_err:.3g} m / {free.rot_err:.3g} rad above {c.hold_pos_err:.3g} m / "
                   f"{c.hold_rot_err:.3g} rad: target out of reach")
        return ArmIKResult(side, q_prev, "held", sol.pos_err, sol.rot_err, sol.iterations, why)

    def sweep(self, side: str, q_from, q_to, samples: int = 8) -> float:
        """Largest distance [m] of the palm from the straight line between its positions at ``q_from`` and
        ``q_to`` while the joints move straight from one to the other."""
        q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
        a, b = self.fk(side, q_from).translation, self.fk(side, q_to).translation
        return max(float(np.linalg.norm(self.fk(side, q_from + u * (q_to - q_from)).translation - (a + u * (b - a))))
                   for u in np.linspace(0.0, 1.0, samples + 1)[1:-1])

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
