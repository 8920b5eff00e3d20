"""Operator samples and the rotation helpers the retargeting library shares (numpy + pinocchio, no transport).

A ``SideInput`` is one side of one operator sample: the controller pose (x^c, Q^c) in the operator's tracking
frame, the finger signals b^finger (1..32 values) and whether the side is tracked. Rotations are 3x3 matrices
throughout the library; quaternions (w, x, y, z) only at the boundary (``SideInput.from_quat``, messages).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from shared.action_layout import SIDES
from shared.messages import HandInput, OperatorInput

MAX_FINGER_SIGNALS = 32
_ORTHO_TOL = 1e-6


def quat_to_matrix(quat_wxyz) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> rotation matrix (the quaternion is normalised first)."""
    w, x, y, z = np.asarray(quat_wxyz, float)
    q = pin.Quaternion(w, x, y, z)
    q.normalize()
    return q.toRotationMatrix()


def matrix_to_quat(rotation) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z) with w >= 0."""
    x, y, z, w = pin.Quaternion(np.asarray(rotation, float)).coeffs()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def rotation_angle(rotation) -> float:
    """Angle [rad] of a rotation matrix (of a relative rotation R_a^T R_b: the angle between R_a and R_b)."""
    c = (np.trace(np.asarray(rotation, float)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def check_rotation(rotation, what: str) -> np.ndarray:
    """``rotation`` as a float 3x3 proper rotation matrix, or a ValueError naming ``what``."""
    r = np.asarray(rotation, float)
    if r.shape != (3, 3):
        raise ValueError(f"{what}: expected a 3x3 rotation matrix, got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError(f"{what}: contains NaN or inf")
    if np.abs(r.T @ r - np.eye(3)).max() > _ORTHO_TOL or np.linalg.det(r) <= 0:
        raise ValueError(f"{what}: not a rotation matrix (R^T R != I or det <= 0)")
    return r


def check_vector(v, n: int, what: str) -> np.ndarray:
    a = np.asarray(v, float)
    if a.shape != (n,):
        raise ValueError(f"{what}: expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what}: contains NaN or inf")
    return a


@dataclass(frozen=True)
class SideInput:
    """One side of an operator sample (paper Appendix A: b^wrist = (x^c, Q^c), b^finger)."""

    position: np.ndarray  # (3,) controller position x^c [m], operator tracking frame
    rotation: np.ndarray  # (3, 3) controller orientation Q^c
    fingers: np.ndarray  # (n,) finger signals b^finger, 1 <= n <= 32
    tracked: bool = True

    def __post_init__(self):
        object.__setattr__(self, "position", check_vector(self.position, 3, "position"))
        object.__setattr__(self, "rotation", check_rotation(self.rotation, "rotation"))
        f = np.asarray(self.fingers, float).reshape(-1)
        if not 1 <= f.size <= MAX_FINGER_SIGNALS:
            raise ValueError(f"fingers: expected 1..{MAX_FINGER_SIGNALS} signals, got {f.size}")
        if not np.all(np.isfinite(f)):
            raise ValueError("fingers: contains NaN or inf")
        object.__setattr__(self, "fingers", f)

    @classmethod
    def from_quat(cls, position, quat_wxyz, fingers, tracked: bool = True) -> "SideInput":
        q = check_vector(quat_wxyz, 4, "quat_wxyz")
        n = float(np.linalg.norm(q))
        if not 0.9 < n < 1.1:
            raise ValueError(f"quat_wxyz: must be (near) unit length, norm is {n:.4g}")
        return cls(position, quat_to_matrix(q), fingers, tracked)

    @classmethod
    def from_hand_input(cls, hand: HandInput) -> "SideInput":
        return cls.from_quat(hand.pos, hand.quat_wxyz, hand.fingers, hand.tracked)


def side_inputs(msg: OperatorInput) -> dict[str, SideInput]:
    """The two sides of an ``OperatorInput`` message, keyed "left" / "right"."""
    return {side: SideInput.from_hand_input(getattr(msg, side)) for side in SIDES}
