"""Controller-pivot calibration, paper eq. (21), Appendix A.

The tracked controller origin is not the wrist's rotation centre. While the operator keeps the wrist still and
turns the hand, the point x^c_k + Q^c_k rho stays put for the right pivot rho (controller coordinates):

    (rho*, x̄^w) = argmin_{rho, x} sum_k || x^c_k + Q^c_k rho - x ||^2,        x^w_t = x^c_t + Q^c_t rho*.

Eliminating x (it is the mean of x^c_k + Q^c_k rho) leaves a 3x3 normal equation in rho whose matrix,
sum_k (Q_k - Q̄)^T (Q_k - Q̄), is singular when the rotations turn about fewer than two axes: such input is
rejected with an error rather than returning an arbitrary pivot.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from services.teleop.poses import check_rotation

MIN_POSES = 3
MIN_ROTATION_SPREAD = 0.05  # rad: RMS spread of the rotations about their weakest axis (~3 deg)


class PivotCalibration(NamedTuple):
    rho: np.ndarray  # (3,) pivot rho* in controller coordinates [m]
    wrist_centre: np.ndarray  # (3,) stationary wrist centre x̄^w, tracking frame [m]
    residual: float  # RMS of || x^c_k + Q^c_k rho* - x̄^w || over the poses [m]


def calibrate_pivot(positions, rotations, min_rotation_spread: float = MIN_ROTATION_SPREAD) -> PivotCalibration:
    """Least-squares pivot and wrist centre from N_cal controller poses, paper eq. (21), Appendix A.

    ``positions``: (N, 3) controller positions x^c_k; ``rotations``: (N, 3, 3) orientations Q^c_k. Raises a
    ValueError naming the field for too few poses, bad shapes, non-rotations, or rotations without the diversity
    that makes rho observable (spread about the weakest axis below ``min_rotation_spread`` rad).
    """
    x = np.asarray(positions, float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions: expected shape (N, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions: contains NaN or inf")
    q = np.asarray(rotations, float)
    if q.shape != (len(x), 3, 3):
        raise ValueError(f"rotations: expected shape ({len(x)}, 3, 3) to match positions, got {q.shape}")
    if len(x) < MIN_POSES:
        raise ValueError(f"positions: pivot calibration needs at least {MIN_POSES} poses, got {len(x)}")
    for k, r in enumerate(q):
        check_rotation(r, f"rotations[{k}]")
    a = q - q.mean(axis=0)  # (N, 3, 3): Q_k - Q̄
    b = -(x - x.mean(axis=0))  # (N, 3): the residual is A_k rho - b_k
    normal = np.einsum("kji,kjl->il", a, a)  # sum_k A_k^T A_k
    spread = float(np.sqrt(max(np.linalg.eigvalsh(normal)[0], 0.0) / len(x)))
    if spread < min_rotation_spread:
        raise ValueError(
            f"rotations: spread about the weakest axis is {spread:.3g} rad, below {min_rotation_spread:.3g} rad: "
            "turn the hand about at least two axes while keeping the wrist still")
    rho = np.linalg.solve(normal, np.einsum("kji,kj->i", a, b))
    points = x + q @ rho  # x^c_k + Q^c_k rho for every k
    centre = points.mean(axis=0)
    residual = float(np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1))))
    return PivotCalibration(rho, centre, residual)


def corrected_wrist(x_c, q_c, rho) -> np.ndarray:
    """x^w_t = x^c_t + Q^c_t rho*, paper eq. (21), Appendix A: the wrist centre from one controller pose."""
    return np.asarray(x_c, float) + np.asarray(q_c, float) @ np.asarray(rho, float)
