"""Command-source mux: the policy drives the robot unless an operator has taken over.

Driven by TakeoverEvents: ``request`` -> the mux decides ``engaged`` or ``rejected`` (with a reason); ``released``
from the holder gives control back to the policy. While teleop is engaged, policy chunks are ignored; while it is
not, teleop commands are ignored. A request is rejected when another operator holds the robot, or when the
operator's latest preview command (a teleop JointCommand sent just before the request) is too far from the
robot's current command: takeover is allowed only once arm-pose and hand-command differences pass tolerances
(paper, Anchored Delta-Cmd DAgger: pre-align, then anchor at the robot command).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared import action_layout as al


@dataclass(frozen=True)
class TakeoverDecision:
    kind: str  # "engaged" | "rejected" | "released"
    operator_id: str
    reason: str = ""


@dataclass
class SourceMux:
    arm_tolerance: float = 0.35  # rad, max |preview - command| over arm joints for a takeover
    hand_tolerance: float = 0.35  # normalised units, over hand channels
    holder: str | None = None  # operator id while teleop is engaged

    @property
    def source(self) -> str:
        return "policy" if self.holder is None else "teleop"

    def request(self, operator_id: str, command: np.ndarray, preview: np.ndarray | None) -> TakeoverDecision:
        """Decide a takeover request; ``command`` is the robot's current command, ``preview`` the operator's."""
        op = operator_id or "anonymous"
        if self.holder is not None and self.holder != op:
            return TakeoverDecision("rejected", op, f"robot is held by operator {self.holder!r}")
        if preview is not None:
            reason = self._misaligned(np.asarray(command, np.float64), np.asarray(preview, np.float64))
            if reason:
                return TakeoverDecision("rejected", op, reason)
        self.holder = op
        return TakeoverDecision("engaged", op, "")

    def release(self, operator_id: str) -> TakeoverDecision | None:
        """Release by the holder; None (ignored) from anyone else or when nobody holds the robot."""
        op = operator_id or "anonymous"
        if self.holder is None or self.holder != op:
            return None
        self.holder = None
        return TakeoverDecision("released", op, "")

    def force_release(self, reason: str) -> TakeoverDecision | None:
        if self.holder is None:
            return None
        op, self.holder = self.holder, None
        return TakeoverDecision("released", op, reason)

    def _misaligned(self, command: np.ndarray, preview: np.ndarray) -> str:
        for group in al.GROUPS:
            tol = self.arm_tolerance if group.kind == "arm" else self.hand_tolerance
            diff = np.abs(preview[group.slice] - command[group.slice])
            worst = int(np.argmax(diff))
            if diff[worst] > tol:
                name = al.NAMES[group.slice.start + worst]
                return (f"not aligned: {name} differs from the robot command by {diff[worst]:.3f} "
                        f"{'rad' if group.kind == 'arm' else '(normalised)'} (tolerance {tol})")
        return ""
