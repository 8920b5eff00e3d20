"""The retargeting pipeline, one implementation for teleop and for converting human demonstrations in training:
operator sample -> A_t, the 24-vector of the shared action space (paper eq. (6)).

Per side, every sample (Appendix A):
  pivot correction x^w = x^c + Q^c rho (eq. (21)) -> EMA / Slerp filter with rate limits (eq. (22))
  -> RelPose from the anchor (eq. (7)) -> dual-arm IK from the previous command (eq. (8), H_arm)
  -> H_hand on the finger signals (eq. (8)), absolute, or anchored at takeover (eq. (20)).

    r = Retargeter(RetargetConfig(), pivots={"left": rho_l, "right": rho_r})   # rho from calibrate_pivot
    r.start(q_robot, inputs)       # t0: anchor at the robot's pose, hands absolute       -> Step
    r.step(inputs)                 # every sample                                         -> Step
    r.take_over(q_robot, inputs)   # t_take: anchor at the robot's command, hands eq. (20) -> Step (= q_robot)

``inputs`` maps "left"/"right" to ``SideInput`` (``poses.side_inputs(msg)`` for an ``OperatorInput``). An
untracked side holds its last command (arm and hand) and keeps its filter state, so reacquiring is rate-limited.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Mapping, NamedTuple

import numpy as np
import pinocchio as pin

from services.teleop.anchored import Anchor
from services.teleop.calibration import corrected_wrist
from services.teleop.filters import FilterParams, Filtered, HandFilter, PoseFilter
from services.teleop.hand import HandCalibration, hand_retarget
from services.teleop.ik import DualArmIK, DualIKResult, IKConfig
from services.teleop.poses import SideInput, check_rotation, check_vector
from services.teleop.relpose import rel_pose
from shared import action_layout as al

HAND_SLICE = {"left": al.LEFT_HAND, "right": al.RIGHT_HAND}


def _glove_both() -> dict[str, HandCalibration]:
    return {side: HandCalibration.glove() for side in al.SIDES}


@dataclass(frozen=True)
class RetargetConfig:
    filter: FilterParams = FilterParams()
    ik: IKConfig = IKConfig()
    hands: dict[str, HandCalibration] = field(default_factory=_glove_both)
    frame: np.ndarray | None = None  # R_a: operator tracking frame -> robot world (eq. (7)); None: identity
    scale: float = 1.0  # operator translation -> robot translation

    def __post_init__(self):
        if abs(self.filter.dt - self.ik.dt) > 1e-12:
            raise ValueError(f"ik.dt {self.ik.dt} differs from filter.dt {self.filter.dt}: use with_dt()")
        if set(self.hands) != set(al.SIDES):
            raise ValueError(f"hands: expected calibrations for {al.SIDES}, got {tuple(self.hands)}")
        if self.frame is not None:
            object.__setattr__(self, "frame", check_rotation(self.frame, "frame"))
        if not self.scale > 0.0:
            raise ValueError(f"scale: must be > 0, got {self.scale}")

    def with_dt(self, dt: float) -> "RetargetConfig":
        """The same configuration for another sample interval (filter limits and joint-rate box both follow)."""
        return dataclasses.replace(self, filter=dataclasses.replace(self.filter, dt=dt),
                                   ik=dataclasses.replace(self.ik, dt=dt))


class Step(NamedTuple):
    action: np.ndarray  # (24,) A_t
    ik: DualIKResult
    targets: dict[str, pin.SE3 | None]  # X*_t per side (None: untracked)
    filtered: dict[str, Filtered | None]


class Retargeter:
    def __init__(self, config: RetargetConfig = RetargetConfig(), pivots: Mapping[str, np.ndarray] | None = None,
                 ik: DualArmIK | None = None):
        self.config = config
        self.ik = ik or DualArmIK(config.ik)
        self.filters = {side: PoseFilter(config.filter) for side in al.SIDES}
        self.hand_filters = {side: HandFilter(config.filter.alpha_hand) for side in al.SIDES}
        self.pivots = {side: np.zeros(3) for side in al.SIDES}
        for side, rho in (pivots or {}).items():
            self.set_pivot(side, rho)
        self.anchor: Anchor | None = None
        self._last: np.ndarray | None = None

    def set_pivot(self, side: str, rho) -> None:
        """The controller pivot rho* of ``side`` (``calibrate_pivot(...).rho``, eq. (21))."""
        if side not in self.pivots:
            raise ValueError(f"side: expected one of {al.SIDES}, got {side!r}")
        self.pivots[side] = check_vector(rho, 3, f"pivots[{side}]")

    @property
    def last_command(self) -> np.ndarray | None:
        return None if self._last is None else self._last.copy()

    def start(self, q_robot, inputs: Mapping[str, SideInput]) -> Step:
        """Calibration pose t0 (eq. (7)): filters restarted, arms anchored at the robot's pose, hands absolute."""
        for f in self.filters.values():
            f.reset()
        return self._anchor_at(q_robot, inputs, anchored_hands=False)

    def take_over(self, q_robot, inputs: Mapping[str, SideInput]) -> Step:
        """Takeover t_take (eq. (20)): arms and hands anchored at the robot's command ``q_robot``; the returned
        action is ``q_robot`` exactly."""
        return self._anchor_at(q_robot, inputs, anchored_hands=True)

    def step(self, inputs: Mapping[str, SideInput]) -> Step:
        if self.anchor is None:
            raise RuntimeError("Retargeter: call start() or take_over() before step()")
        sides = self._sides(inputs)
        filtered = {s: self._filter(s, sides[s]) if sides[s].tracked else None for s in al.SIDES}
        return self._command(sides, filtered)

    def _sides(self, inputs: Mapping[str, SideInput]) -> dict[str, SideInput]:
        missing = [s for s in al.SIDES if s not in inputs]
        if missing:
            raise ValueError(f"inputs: missing side(s) {missing}")
        return {s: inputs[s] for s in al.SIDES}

    def _filter(self, side: str, inp: SideInput) -> Filtered:
        return self.filters[side].step(corrected_wrist(inp.position, inp.rotation, self.pivots[side]), inp.rotation)

    def _anchor_at(self, q_robot, inputs, anchored_hands: bool) -> Step:
        q = check_vector(q_robot, al.ACTION_DIM, "q_robot")
        sides = self._sides(inputs)
        untracked = [s for s in al.SIDES if not sides[s].tracked]
        if untracked:
            raise ValueError(f"inputs: side(s) {untracked} not tracked; cannot anchor")
        filtered = {s: self._filter(s, sides[s]) for s in al.SIDES}
        q = al.clip(q)
        self.ik.reset(q)  # the anchor's posture is the one preferred near singular configurations
        hands = {s: hand_retarget(sides[s].fingers, self.config.hands[s]) for s in al.SIDES}
        for s in al.SIDES:
            self.hand_filters[s].reset(hands[s])  # the anchor's hand signal is the filter's state
        self.anchor = Anchor(
            command=q,
            source={s: pin.SE3(filtered[s].rotation, filtered[s].position) for s in al.SIDES},
            ee={s: self.ik.fk(s, q[al.GROUP[f"{s}_arm"].slice]) for s in al.SIDES},
            hand_source=hands if anchored_hands else None,
        )
        self._last = q
        return self._command(sides, filtered, hands)

    def _command(self, sides: dict[str, SideInput], filtered: dict[str, Filtered | None],
                 hands: dict[str, np.ndarray] | None = None) -> Step:
        a, c = self.anchor, self.config
        targets = {s: None if f is None else rel_pose(pin.SE3(f.rotation, f.position), a.source[s], a.ee[s],
                                                       c.frame, c.scale)
                   for s, f in filtered.items()}
        ik = self.ik.solve(targets, self._last)
        action = ik.write_into(self._last.copy())
        for s in al.SIDES:
            if filtered[s] is None:
                continue  # untracked: the hand holds too
            h = hands[s] if hands is not None else self.hand_filters[s].step(hand_retarget(sides[s].fingers,
                                                                                           c.hands[s]))
            action[HAND_SLICE[s]] = a.hand_command(s, h)
        self._last = action
        return Step(action.copy(), ik, targets, filtered)
