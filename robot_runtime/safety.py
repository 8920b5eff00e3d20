"""Safety layer between the command sources and the HAL, and the command watchdog.

Every command goes through ``SafetyLayer.filter`` before ``send_joint_target``: a non-finite or wrongly shaped
command is rejected (the last safe command is kept), the rest is clipped to the joint limits and then rate
limited per step to ``max_rate * dt`` around the previous safe command. Clipping first and rate limiting around
an in-limits command keeps the result inside the limits (the box is convex).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared.hal import JointLimits


@dataclass
class SafetyReport:
    clipped: bool = False
    rate_limited: bool = False
    nonfinite_rejected: bool = False


@dataclass
class SafetyLayer:
    limits: JointLimits
    dt: float
    rate_scale: float = 1.0  # multiplies limits.max_rate (1.0 = shared.action_layout.MAX_RATE by default)
    last_safe: np.ndarray | None = None
    counters: dict[str, int] = field(default_factory=lambda: {"clipped": 0, "rate_limited": 0,
                                                               "nonfinite_rejected": 0})

    def __post_init__(self) -> None:
        if self.dt <= 0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        self.max_step = np.asarray(self.limits.max_rate, np.float64) * self.dt * self.rate_scale

    def reset(self, q: np.ndarray) -> None:
        """Start from a known configuration (the measured one at start-up or after an episode reset)."""
        q = np.asarray(q, np.float64)
        self.last_safe = self.limits.clip(np.where(np.isfinite(q), q, self.limits.lower))

    def filter(self, q_target) -> tuple[np.ndarray, SafetyReport]:
        """The safe command for this step and what was done to get it."""
        if self.last_safe is None:
            raise RuntimeError("SafetyLayer.filter before reset(q)")
        rep = SafetyReport()
        try:
            q = np.asarray(q_target, np.float64)
        except (TypeError, ValueError):
            q = None
        if q is None or q.shape != self.last_safe.shape or not np.isfinite(q).all():
            rep.nonfinite_rejected = True
            self.counters["nonfinite_rejected"] += 1
            return self.last_safe.copy(), rep
        clipped = self.limits.clip(q)
        if not np.array_equal(clipped, q):
            rep.clipped = True
            self.counters["clipped"] += 1
        step = np.clip(clipped - self.last_safe, -self.max_step, self.max_step)
        out = self.last_safe + step
        if not np.array_equal(out, clipped):
            rep.rate_limited = True
            self.counters["rate_limited"] += 1
        out = self.limits.clip(out)  # float round-off at the bounds
        self.last_safe = out
        return out.copy(), rep


@dataclass
class Watchdog:
    """Freshness of the command stream: fresh, then hold the last safe command, then safe stop.

    ``hold_after_s``: no fresh command for this long -> hold; ``stop_after_s`` (longer) -> safe stop. A fresh
    command resumes at once.
    """

    hold_after_s: float = 0.1
    stop_after_s: float = 1.0
    last_fresh: float | None = None  # clock time of the last fresh command; None = never (idle)

    def __post_init__(self) -> None:
        if not 0 <= self.hold_after_s < self.stop_after_s:
            raise ValueError(f"need 0 <= hold_after_s < stop_after_s, got {self.hold_after_s}, {self.stop_after_s}")

    def fresh(self, now: float) -> None:
        self.last_fresh = now

    def forget(self) -> None:
        """Back to idle (no command stream expected), e.g. after an episode reset."""
        self.last_fresh = None

    def state(self, now: float) -> str:
        """'idle' (never commanded), 'ok', 'hold' or 'stop'."""
        if self.last_fresh is None:
            return "idle"
        age = now - self.last_fresh
        if age <= self.hold_after_s:
            return "ok"
        return "hold" if age <= self.stop_after_s else "stop"
