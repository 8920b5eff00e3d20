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
goes on once the target returns near its branch. ``reset(nominal)`` forgets the goals (at every re-anchoring) and
sets the arms' nominal posture (the anchor's command; the robot's rest posture by default).

Posture near singular configurations: where the palm Jacobian (position and weighted rotation rows, as the solver
weighs them) has a singular value below ``posture_sv`` (the rest posture: joint 5 at 0 puts joints 4 and 6 on one
axis, and with the arm folded joints 1 and 5 nearly line up), the exact solution of a slightly turned or noisy palm
swings joints 1, 4, 5, 6 by up to a radian while the palm stays put, and nothing brings them back: a tracker's
noise or a hand's small deviation random-walks the arm along that near-null space. There the IK instead solves
the regularised problem  min_q ||W e(q)||^2 + mu ||q - q_nominal||^2  (``posture_solve``) with
mu = ``posture_weight`` (1 - s_min / ``posture_sv``)^2: the few hundredths of a radian of palm rotation the robot
cannot make cheaply are left as residual (well inside ``hold_rot_err``) and the null-space motion returns to the
nominal posture. Away from singular configurations (s_min >= ``posture_sv``) mu is 0 and the solve is exact.
Off by default (``posture_weight`` 0: every reachable target is reached to the solver's tolerance, as live teleop
expects); the conversion of human demonstrations turns it on (``DEMO_POSTURE``, measured in
docs/action_alignment_study.md).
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
    posture_sv: float = 0.04  # weighted Jacobian singular value below which the nominal posture is preferred
    posture_weight: float = 0.0  # mu at a fully singular configuration (0: exact IK everywhere, the default)
    solver: IKParams = field(default_factory=lambda: IKParams(max_iters=20))
    free_solver: IKParams = field(default_factory=IKParams)  # the unboxed solve (more iterations: it may be far)

    def __post_init__(self):
        for name in ("dt", "max_joint_rate", "hold_pos_err", "hold_rot_err", "max_reconfigure", "max_sweep",
                     "posture_sv"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not self.posture_weight >= 0.0:
            raise ValueError(f"posture_weight: must be >= 0, got {self.posture_weight}")


DEMO_POSTURE = {"posture_sv": 0.04, "posture_weight": 4e-4}  # IKConfig fields for converting human demonstrations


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


def weighted_jacobian(kin: ArmKinematics, q_arm, rot_weight: float) -> np.ndarray:
    """The palm's 6x6 LOCAL Jacobian with the rotation rows weighted as the solver weighs them."""
    q = kin.full_q(np.asarray(q_arm, float))
    pin.computeJointJacobians(kin.model, kin.data, q)
    j = pin.getFrameJacobian(kin.model, kin.data, kin.frame_id, pin.ReferenceFrame.LOCAL)[:, :6]
    return j * np.array([1.0, 1.0, 1.0, rot_weight, rot_weight, rot_weight])[:, None]


def min_singular_value(kin: ArmKinematics, q_arm, rot_weight: float) -> float:
    """How close ``q_arm`` is to a singular configuration: the smallest singular value of the weighted Jacobian
    (0.0013 at the rest posture, 0.05-0.1 over the table)."""
    return float(np.linalg.svd(weighted_jacobian(kin, q_arm, rot_weight), compute_uv=False)[-1])


def posture_solve(kin: ArmKinematics, target: pin.SE3, q_init, lower, upper, q_nominal, mu: float,
                  params: IKParams) -> IKSolution:
    """Regularised IK: Gauss-Newton on  ||W e(q)||^2 + mu ||q - q_nominal||^2  from ``q_init`` inside the box
    [``lower``, ``upper``] (intersected with the joint limits). Its optimum tracks the palm in the directions the
    arm moves well and keeps the near-null ones (singular values << sqrt(mu)) at the nominal posture."""
    lo, hi = np.maximum(kin.lower, lower), np.minimum(kin.upper, upper)
    q, nominal = np.clip(np.asarray(q_init, float), lo, hi), np.asarray(q_nominal, float)
    eye = mu * np.eye(6)
    for it in range(params.max_iters + 1):
        j = weighted_jacobian(kin, q, params.rot_weight)
        cur = pin.updateFramePlacement(kin.model, kin.data, kin.frame_id)
        err = pin.log6(cur.actInv(target)).vector
        pos_err, rot_err = float(np.linalg.norm(target.translation - cur.translation)), float(np.linalg.norm(err[3:]))
        if it == params.max_iters:
            break
        e = err * np.array([1.0, 1.0, 1.0, params.rot_weight, params.rot_weight, params.rot_weight])
        dq = np.linalg.solve(j.T @ j + eye, j.T @ e + mu * (nominal - q))
        q_new = np.clip(q + np.clip(params.step * dq, -params.max_dq, params.max_dq), lo, hi)
        if np.max(np.abs(q_new - q)) < params.stall_dq:
            break
        q = q_new
    converged = pos_err < params.pos_tol and rot_err < params.rot_tol
    return IKSolution(q.copy(), converged, pos_err, rot_err, it)


class DualArmIK:
    """IK of both arms on the ``robot_model`` kinematics (palm frame), one ``ArmKinematics`` per side."""

    def __init__(self, config: IKConfig = IKConfig(), frame: str = "palm"):
        self.config = config
        self.kin = {side: ArmKinematics(side, frame, config.solver) for side in al.SIDES}
        self._goal: dict[str, np.ndarray | None] = {side: None for side in al.SIDES}
        self._nominal = {side: al.REST[ARM_SLICE[side]].copy() for side in al.SIDES}

    def reset(self, nominal=None) -> None:
        """Forget the goals of both arms (the next behind-the-target solve starts from the command); ``nominal``
        (a 24-vector, e.g. the anchor's command) becomes the posture preferred near singular configurations."""
        self._goal = {side: None for side in al.SIDES}
        if nominal is not None:
            q = np.asarray(nominal, float)
            if q.shape != (al.ACTION_DIM,) or not np.all(np.isfinite(q)):
                raise ValueError(f"nominal: expected a finite ({al.ACTION_DIM},) command, got shape {q.shape}")
            self._nominal = {side: q[ARM_SLICE[side]].copy() for side in al.SIDES}

    @property
    def nominal(self) -> dict[str, np.ndarray]:
        return {side: q.copy() for side, q in self._nominal.items()}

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
            sol = self._prefer_posture(side, target, sol, q_prev - step, q_prev + step)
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

    def _prefer_posture(self, side: str, target: pin.SE3, sol: IKSolution, lower, upper) -> IKSolution:
        """Near a singular configuration, the regularised solution (``posture_solve``) if it still tracks."""
        c, kin = self.config, self.kin[side]
        if c.posture_weight == 0.0:
            return sol
        s_min = min_singular_value(kin, sol.q, c.solver.rot_weight)
        if s_min >= c.posture_sv:
            return sol
        mu = c.posture_weight * (1.0 - s_min / c.posture_sv) ** 2
        reg = posture_solve(kin, target, sol.q, lower, upper, self._nominal[side], mu, c.solver)
        return reg if self._close_enough(reg) else sol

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
