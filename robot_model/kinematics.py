"""Pinocchio model of one Piper arm + Revo2 hand, built from the same figures as the MuJoCo model, and IK.

Frames: ``flange`` (link6), ``hand_base``, ``palm`` (the grasp point, oriented like the hand base) and
``<finger>_tip``. The configuration is 6 arm joints followed by the 11 hand joints in figure order; use
``hand_q(channels_rad)`` to fill the hand part with the mimic followers set.

IK is damped least squares on the 6 arm joints inside a box (the joint limits, optionally narrowed by the caller,
e.g. to a joint-rate limit around the previous command): ``ArmKinematics.solve`` returns an ``IKSolution``;
``ik`` / ``ik_near`` are the tuple forms the scripted expert uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot_model.figures import (
    ARM_BASES, FINGERS, HAND_BASE_MASS, HAND_CHANNEL_JOINTS, MOUNT_POS, MOUNT_RPY, PALM_SITE_POS, PIPER, REVO2, TIP,
)

N_ARM = 6


def _se3(xyz, rpy=(0.0, 0.0, 0.0)) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(*(float(v) for v in rpy)), np.asarray(xyz, float))


def build_arm_model(side: str, base_pos=None) -> pin.Model:
    """Arm (joint1..6) + hand (11 joints), base placed at ``base_pos`` (default: the scene layout)."""
    model = pin.Model()
    model.name = f"piper_revo2_{side}"
    base = _se3(ARM_BASES[side] if base_pos is None else base_pos)
    parent, placement = 0, base
    for fig in PIPER:
        jid = model.addJoint(parent, pin.JointModelRevoluteUnaligned(np.asarray(fig.axis, float)),
                             placement * _se3(fig.xyz, fig.rpy) if parent == 0 else _se3(fig.xyz, fig.rpy),
                             fig.name, np.array([10.0]), np.array([10.0]), np.array([fig.lower]),
                             np.array([fig.upper]))
        model.appendBodyToJoint(jid, pin.Inertia.FromSphere(fig.mass, 0.02), pin.SE3.Identity())
        parent = jid
    flange_joint = parent
    mount = _se3(MOUNT_POS, MOUNT_RPY)
    model.addFrame(pin.Frame("flange", flange_joint, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame("hand_base", flange_joint, mount, pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame("palm", flange_joint, mount * _se3(PALM_SITE_POS), pin.FrameType.OP_FRAME))
    model.appendBodyToJoint(flange_joint, pin.Inertia.FromSphere(HAND_BASE_MASS, 0.03), mount)
    joint_of = {"base": (flange_joint, mount)}
    for fig in REVO2[side]:
        pj, pm = joint_of[fig.parent]
        jid = model.addJoint(pj, pin.JointModelRevoluteUnaligned(np.asarray(fig.axis, float)),
                             pm * _se3(fig.xyz, fig.rpy), fig.name, np.array([1.0]), np.array([5.0]),
                             np.array([fig.lower]), np.array([fig.upper]))
        model.appendBodyToJoint(jid, pin.Inertia.FromSphere(fig.mass, 0.005), pin.SE3.Identity())
        joint_of[fig.name] = (jid, pin.SE3.Identity())
        finger = fig.name.split("_")[0]
        if fig.name.endswith("distal") and finger in FINGERS:
            model.addFrame(pin.Frame(f"{finger}_tip", jid, _se3(TIP[side][finger]), pin.FrameType.OP_FRAME))
    return model


def hand_q(side: str, channels_rad) -> np.ndarray:
    """11 hand joint angles from the 6 driven joint angles [rad], mimic followers included."""
    drive = dict(zip(HAND_CHANNEL_JOINTS, np.asarray(channels_rad, float)))
    out = []
    for fig in REVO2[side]:
        out.append(drive[fig.mimic[0]] * fig.mimic[1] if fig.mimic else drive[fig.name])
    return np.asarray(out)


@dataclass(frozen=True)
class IKParams:
    """Damped least squares on the 6 arm joints (hand joints held)."""

    max_iters: int = 60
    damping: float = 1e-3
    step: float = 1.0
    pos_tol: float = 5e-4  # m
    rot_tol: float = 5e-3  # rad
    rot_weight: float = 0.3  # relative weight of orientation error (m per rad)
    max_dq: float = 0.3  # rad per iteration
    stall_dq: float = 1e-9  # rad: an iteration that moves no joint more than this ends the solve (not converged)


@dataclass(frozen=True)
class IKSolution:
    """Where the solver ended: ``q`` (6 arm joints, inside the box it was given) and its residual to the target."""

    q: np.ndarray
    converged: bool
    pos_err: float  # m
    rot_err: float  # rad (angle of the remaining rotation); 0-weighted but still reported when position-only
    iterations: int


class ArmKinematics:
    """FK and IK of one arm for one frame (default ``palm``)."""

    def __init__(self, side: str, frame: str = "palm", params: IKParams = IKParams()):
        self.side, self.params = side, params
        self.model = build_arm_model(side)
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(frame)
        self.lower = self.model.lowerPositionLimit[:N_ARM].copy()
        self.upper = self.model.upperPositionLimit[:N_ARM].copy()
        self._q = pin.neutral(self.model)
        w = np.array([1, 1, 1, params.rot_weight, params.rot_weight, params.rot_weight], float)
        self._weights = {False: w, True: np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])}

    def full_q(self, q_arm, hand_rad=None) -> np.ndarray:
        q = self._q.copy()
        q[:N_ARM] = q_arm
        if hand_rad is not None:
            q[N_ARM:] = hand_q(self.side, hand_rad)
        return q

    def fk(self, q_arm, frame: str | None = None, hand_rad=None) -> pin.SE3:
        fid = self.frame_id if frame is None else self.model.getFrameId(frame)
        q = self.full_q(q_arm, hand_rad)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[fid].copy()

    def solve(self, target: pin.SE3, q_init, lower=None, upper=None, position_only: bool = False,
              params: IKParams | None = None) -> IKSolution:
        """Damped least squares from ``q_init`` (clipped into the box), each iterate projected into the box
        [``lower``, ``upper``] (default: the joint limits; a narrower box is intersected with them); ``params``
        overrides the solver's own for this call.

        Returns at the first iterate within tolerance: a target already reached returns ``q_init`` unchanged.
        """
        p, model, data, fid = params or self.params, self.model, self.data, self.frame_id
        lo = self.lower if lower is None else np.maximum(self.lower, lower)
        hi = self.upper if upper is None else np.minimum(self.upper, upper)
        if np.any(lo > hi):
            raise ValueError(f"IK box is empty: lower {np.round(lo, 4)} > upper {np.round(hi, 4)} somewhere")
        q = self.full_q(np.clip(np.asarray(q_init, float), lo, hi))
        w = self._weights[position_only]
        pos_err = rot_err = np.inf
        for it in range(p.max_iters + 1):
            pin.computeJointJacobians(model, data, q)  # forward kinematics + joint Jacobians in one pass
            cur = pin.updateFramePlacement(model, data, fid)
            err_local = pin.log6(cur.actInv(target)).vector  # twist in the frame, to reach the target
            pos_err = float(np.linalg.norm(target.translation - cur.translation))
            rot_err = float(np.linalg.norm(err_local[3:]))
            if pos_err < p.pos_tol and (position_only or rot_err < p.rot_tol):
                return IKSolution(q[:N_ARM].copy(), True, pos_err, rot_err, it)
            if it == p.max_iters:
                break
            j = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL)[:, :N_ARM] * w[:, None]
            e = err_local * w
            dq = j.T @ np.linalg.solve(j @ j.T + p.damping * np.eye(6), e)
            dq = np.clip(p.step * dq, -p.max_dq, p.max_dq)
            q_new = np.clip(q[:N_ARM] + dq, lo, hi)
            if np.max(np.abs(q_new - q[:N_ARM])) < p.stall_dq:  # pinned by the box: more iterations change nothing
                return IKSolution(q[:N_ARM].copy(), False, pos_err, rot_err, it)
            q[:N_ARM] = q_new
        return IKSolution(q[:N_ARM].copy(), False, pos_err, rot_err, p.max_iters)

    def ik(self, target: pin.SE3, q_init, position_only: bool = False) -> tuple[np.ndarray, bool, float]:
        """Solve for the arm joints within the joint limits; returns (q_arm, converged, position error [m])."""
        sol = self.solve(target, q_init, position_only=position_only)
        return sol.q, sol.converged, sol.pos_err

    def ik_near(self, target: pin.SE3, q_near, n_restarts: int = 24, seed: int = 0
                ) -> tuple[np.ndarray, bool, float]:
        """IK from ``q_near`` first, then from deterministic restarts; the converged solution nearest ``q_near``.

        For free-space moves (the expert interpolates joints towards it): avoids the local minima that a single
        warm start falls into when the target is far.
        """
        q_near = np.asarray(q_near, float)
        q, ok, err = self.ik(target, q_near)
        if ok:
            return q, ok, err
        rng = np.random.default_rng(seed)
        best, best_key = (q, ok, err), (1, err)
        for _ in range(n_restarts):
            q0 = rng.uniform(self.lower, self.upper)
            q0[0] = q_near[0] + rng.normal(0.0, 0.3)  # stay on the same side of the base
            qi, oki, erri = self.ik(target, q0)
            key = (0, float(np.linalg.norm(qi - q_near))) if oki else (1, erri)
            if key < best_key:
                best, best_key = (qi, oki, erri), key
        return best
