"""Anchored Delta-Cmd, paper eq. (20), Appendix A: takeover without a command jump.

At takeover t_take the robot's command is frozen as the anchor; afterwards only the operator's change since
t_take moves it. Hands (eq. (20)):

    m^exec_t = clip( m^rob_t_take + [H_hand(b_t) - H_hand(b_t_take)], m_min, m_max ).

Arms, "the same anchored relative-motion principle": RelPose (eq. (7)) anchored at t_take instead of t0, i.e. the
operator's wrist motion since t_take applied to the end-effector pose of the robot command at t_take:
X*_t = RelPose(X^src_t; X^src_t_take, FK(q^rob_t_take)), solved by IK initialised from q^rob_t_take. At t_take
the target is that pose, the IK returns its start unchanged, so the executed command is exactly the robot's.

``Anchor`` is the frozen state; ``Retargeter`` (``retarget.py``) builds one at the calibration pose (t0, hands
absolute) and at takeover (t_take, hands by eq. (20)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from shared import action_layout as al


def anchored_delta_cmd(m_rob_take, h_now, h_take, m_min=0.0, m_max=1.0) -> np.ndarray:
    """m^exec = clip(m^rob(t_take) + H(b_t) - H(b_take), m_min, m_max), paper eq. (20), Appendix A."""
    m = np.asarray(m_rob_take, float) + (np.asarray(h_now, float) - np.asarray(h_take, float))
    return np.clip(m, m_min, m_max)


@dataclass(frozen=True)
class Anchor:
    """What is frozen at the anchor time (t0 for eq. (7), t_take for eq. (20)), per side."""

    command: np.ndarray  # (24,) robot command A at the anchor time
    source: dict[str, pin.SE3]  # operator's filtered wrist pose X^src at the anchor time
    ee: dict[str, pin.SE3]  # end-effector pose of ``command`` (FK of its arm joints)
    hand_source: dict[str, np.ndarray] | None = None  # H_hand(b_take) per side; None: hands absolute (eq. (8))

    def __post_init__(self):
        c = np.asarray(self.command, float)
        if c.shape != (al.ACTION_DIM,) or not np.all(np.isfinite(c)):
            raise ValueError(f"command: expected a finite ({al.ACTION_DIM},) action, got shape {c.shape}")
        c = c.copy()
        c.setflags(write=False)
        object.__setattr__(self, "command", c)

    @property
    def anchored_hands(self) -> bool:
        return self.hand_source is not None

    def hand_command(self, side: str, h_now: np.ndarray) -> np.ndarray:
        """The executed hand command for ``side``: eq. (20) when anchored, H_hand(b_t) itself otherwise."""
        if self.hand_source is None:
            return h_now
        g = al.GROUP[f"{side}_hand"].slice
        return anchored_delta_cmd(self.command[g], h_now, self.hand_source[side], al.LOWER[g], al.UPPER[g])
