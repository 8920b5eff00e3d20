"""The tracking gate: from accepted packets to what the teleop loop does each control tick (transport-free).

States (``Decision.state``) and what the loop does in each:

    waiting   no good input yet (or since ``rearm``): send nothing of the operator's
    live      every required side has a new tracked sample this tick: retarget ``inputs``
    bridging  a required side is silent or untracked for <= gap_budget_s: retarget ``inputs``, that side held at
              its last tracked pose or extrapolated at constant velocity (<= max_extrapolation_s)
    hold      a required side lost for longer: keep sending the last safe command (``inputs`` is None)
    released  lost for more than release_after_s: hand the robot back (safe stop / policy); latched until
              ``rearm()``, so the takeover flow, not the input, decides when to engage again

    waiting --(recover_packets good packets)--> live <--> bridging --(gap > budget)--> hold
    hold --(recover_packets good packets, gap <= budget)--> live;   hold --(gap > release_after_s)--> released

A side is lost when its newest tracked sample arrived too long ago: packets that stop, packets rejected by the
hygiene (stale, reordered: never executed) and packets with ``tracked`` false all age it. A side outside
``required_sides`` never holds the robot; past the gap budget it is passed on untracked (the retargeter holds
that arm and hand).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from services.teleop.hygiene_config import HygieneConfig
from services.teleop.packet import OperatorPacket
from services.teleop.poses import SideInput
from shared.action_layout import SIDES

State = Literal["waiting", "live", "bridging", "hold", "released"]
STATES: tuple[State, ...] = ("waiting", "live", "bridging", "hold", "released")
GATE_COUNTERS = ("holds", "releases", "recoveries", "extrapolated", *(f"ticks_{s}" for s in STATES))


class Decision(NamedTuple):
    state: State
    inputs: dict[str, SideInput] | None  # what to retarget (live / bridging); None: hold or hand back
    packet: OperatorPacket | None  # the newest accepted packet (buttons, seq), in every state
    age_s: float  # since the required side lost longest was last tracked (inf before any)
    bridged: tuple[str, ...]  # sides held or extrapolated this tick
    changed: bool  # the state differs from the previous tick's


@dataclass
class _Track:
    """The newest tracked sample of one side, and the one before (for the velocity)."""

    arrival_ns: int
    device_ns: int
    position: np.ndarray
    rotation: np.ndarray
    fingers: np.ndarray
    prev: tuple[int, np.ndarray, np.ndarray] | None = None  # (device_ns, position, rotation)
    new: bool = True  # arrived since the last tick


class TrackingGate:
    def __init__(self, config: HygieneConfig = HygieneConfig(), counts: collections.Counter | None = None):
        self.config = config
        self.counts = collections.Counter() if counts is None else counts
        self.state: State = "waiting"
        self.tracks: dict[str, _Track | None] = {s: None for s in SIDES}
        self.packet: OperatorPacket | None = None
        self.streak = 0  # consecutive accepted packets with every required side tracked

    def accept(self, packet: OperatorPacket) -> None:
        """A packet the hygiene accepted (in seq order)."""
        self.packet = packet
        for side in SIDES:
            p = packet.side(side)
            if not p.tracked:
                continue
            old = self.tracks[side]
            prev = None if old is None else (old.device_ns, old.position, old.rotation)
            self.tracks[side] = _Track(packet.arrival_ns, packet.device_ns, p.position, p.rotation, p.fingers, prev)
        full = all(packet.side(s).tracked for s in self.config.required_sides)
        self.streak = self.streak + 1 if full else 0

    def rearm(self) -> None:
        if self.state == "released":
            self._enter("waiting")

    def _age(self, side: str, now: int) -> float:
        t = self.tracks[side]
        return math.inf if t is None else (now - t.arrival_ns) * 1e-9

    def _enter(self, state: State) -> None:
        if state == "hold":
            self.counts["holds"] += 1
            self.streak = 0
        elif state == "released":
            self.counts["releases"] += 1
        elif state == "live" and self.state == "hold":
            self.counts["recoveries"] += 1
        self.state = state

    def decide(self, now_ns: int) -> Decision:
        c, before = self.config, self.state
        age = max(self._age(s, now_ns) for s in c.required_sides)
        if self.state in ("live", "bridging") and age > c.gap_budget_s:
            self._enter("hold")
        if self.state == "hold" and age > c.release_after_s:
            self._enter("released")
        elif self.state in ("waiting", "hold") and age <= c.gap_budget_s and self.streak >= c.recover_packets:
            self._enter("live")
        inputs, bridged = None, ()
        if self.state in ("live", "bridging"):
            inputs, bridged = self._inputs(now_ns)
            self.state = "bridging" if any(s in c.required_sides for s in bridged) else "live"
            self.counts["extrapolated"] += sum(1 for s in bridged if self._can_extrapolate(self.tracks[s]))
        for t in self.tracks.values():
            if t is not None:
                t.new = False
        self.counts[f"ticks_{self.state}"] += 1
        return Decision(self.state, inputs, self.packet, age, bridged, self.state != before)

    def _inputs(self, now: int) -> tuple[dict[str, SideInput], tuple[str, ...]]:
        out, bridged = {}, []
        for side in SIDES:
            t, age = self.tracks[side], self._age(side, now)
            if t is None or age > self.config.gap_budget_s:  # only a side outside required_sides gets here
                p = self.packet.side(side)
                out[side] = SideInput(p.position, p.rotation, p.fingers, tracked=False)
            elif t.new:
                out[side] = SideInput(t.position, t.rotation, t.fingers)
            else:
                pos, rot = self._bridge(t, age)
                out[side] = SideInput(pos, rot, t.fingers)
                bridged.append(side)
        return out, tuple(bridged)

    def _can_extrapolate(self, t: _Track) -> bool:
        c = self.config
        return (c.extrapolate and c.max_extrapolation_s > 0 and t.prev is not None
                and 0 < t.device_ns - t.prev[0] <= c.gap_budget_s * 1e9)

    def _bridge(self, t: _Track, age: float) -> tuple[np.ndarray, np.ndarray]:
        """Hold, or extrapolate at the velocity between the last two samples (device times), for at most
        ``max_extrapolation_s`` past the last sample."""
        if not self._can_extrapolate(t):
            return t.position, t.rotation
        dt = (t.device_ns - t.prev[0]) * 1e-9
        h = min(age, self.config.max_extrapolation_s)
        v = (t.position - t.prev[1]) / dt
        w = pin.log3(t.prev[2].T @ t.rotation) / dt  # body-frame angular velocity
        return t.position + v * h, t.rotation @ pin.exp3(w * h)
