"""Pose filtering and per-interval limits, paper eq. (22), Appendix A.

    x^f_t = alpha_x x^w_t + (1 - alpha_x) x^f_{t-1}                 (EMA on the corrected wrist position)
    Q^f_t = Slerp(Q^f_{t-1}, Q^c_t, alpha_Q)                         (on the measured orientation)
    ||Δx^f_t|| <= v_max Δt,   angle(ΔQ^f_t) <= omega_max Δt,   ΔQ^f_t = (Q^f_{t-1})^T Q^f_t.

Each line is one function (``ema``, ``slerp``, ``limit_translation``, ``limit_rotation``); ``PoseFilter`` chains
them with its state for one side. The first sample after a reset passes through unfiltered (nothing to lag behind).

``HandFilter``: the paper's "light low-pass filtering suppresses sensing noise in the hand commands" (Sec. III-D) —
the same EMA on each side's retargeted hand command, ``alpha_hand`` (by default the wrist's time constant).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin


def ema(prev, new, alpha: float) -> np.ndarray:
    """alpha * new + (1 - alpha) * prev, paper eq. (22), Appendix A (position line)."""
    return alpha * np.asarray(new, float) + (1.0 - alpha) * np.asarray(prev, float)


def slerp(r0, r1, t: float) -> np.ndarray:
    """Spherical linear interpolation of rotations, paper eq. (22), Appendix A: R0 exp(t log(R0^T R1)).

    The shortest geodesic from R0 (t = 0) to R1 (t = 1), as quaternion Slerp with the sign that takes the short way.
    """
    r0 = np.asarray(r0, float)
    return r0 @ pin.exp3(t * pin.log3(r0.T @ np.asarray(r1, float)))


def limit_translation(prev, new, max_step: float) -> tuple[np.ndarray, bool]:
    """``new`` moved back towards ``prev`` so that ||new - prev|| <= max_step (= v_max Δt), paper eq. (22);
    returns (position, limited)."""
    prev, new = np.asarray(prev, float), np.asarray(new, float)
    d = new - prev
    n = float(np.linalg.norm(d))
    if n <= max_step:
        return new, False
    return prev + d * (max_step / n), True


def limit_rotation(prev, new, max_angle: float) -> tuple[np.ndarray, bool]:
    """``new`` turned back towards ``prev`` along the geodesic so that angle(prev^T new) <= max_angle
    (= omega_max Δt), paper eq. (22), Appendix A; returns (rotation, limited)."""
    prev = np.asarray(prev, float)
    w = pin.log3(prev.T @ np.asarray(new, float))
    angle = float(np.linalg.norm(w))
    if angle <= max_angle:
        return np.asarray(new, float), False
    return prev @ pin.exp3(w * (max_angle / angle)), True


@dataclass(frozen=True)
class FilterParams:
    """Coefficients of eq. (22). Defaults: at 90 Hz an EMA of 0.35 lags ~2 samples (~20 ms); the limits allow fast
    manipulation (0.8 m/s, 3 rad/s at the wrist) and stop tracking glitches from becoming commands."""

    alpha_x: float = 0.35
    alpha_q: float = 0.35
    alpha_hand: float = 0.35  # EMA on the retargeted hand command (1: unfiltered)
    v_max: float = 0.8  # m/s
    omega_max: float = 3.0  # rad/s
    dt: float = 1.0 / 90.0  # s, the operator-input interval

    def __post_init__(self):
        for name in ("alpha_x", "alpha_q", "alpha_hand"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: must be in (0, 1], got {getattr(self, name)}")
        for name in ("v_max", "omega_max", "dt"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")


class Filtered(NamedTuple):
    position: np.ndarray  # x^f_t
    rotation: np.ndarray  # Q^f_t
    translation_limited: bool
    rotation_limited: bool


class PoseFilter:
    """Eq. (22) for one side: ``step(x_w, q_c) -> Filtered``; ``reset()`` forgets the state."""

    def __init__(self, params: FilterParams = FilterParams()):
        self.params = params
        self._x: np.ndarray | None = None
        self._q: np.ndarray | None = None

    @property
    def initialised(self) -> bool:
        return self._x is not None

    def reset(self) -> None:
        self._x = self._q = None

    def step(self, x_w, q_c) -> Filtered:
        p = self.params
        if self._x is None:
            self._x, self._q = np.array(x_w, float), np.array(q_c, float)
            return Filtered(self._x.copy(), self._q.copy(), False, False)
        x, lim_x = limit_translation(self._x, ema(self._x, x_w, p.alpha_x), p.v_max * p.dt)
        q, lim_q = limit_rotation(self._q, slerp(self._q, q_c, p.alpha_q), p.omega_max * p.dt)
        self._x, self._q = x, q
        return Filtered(x.copy(), q.copy(), lim_x, lim_q)


class HandFilter:
    """The EMA of eq. (22)'s position line on one side's hand command (6 channels): ``step(h) -> h^f``;
    ``reset(h)`` restarts it at ``h`` (None: the next sample passes through)."""

    def __init__(self, alpha: float = FilterParams.alpha_hand):
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha_hand: must be in (0, 1], got {alpha}")
        self.alpha = float(alpha)
        self._h: np.ndarray | None = None

    def reset(self, h=None) -> None:
        self._h = None if h is None else np.array(h, float)

    def step(self, h) -> np.ndarray:
        self._h = np.array(h, float) if self._h is None else ema(self._h, h, self.alpha)
        return self._h.copy()
