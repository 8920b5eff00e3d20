"""Input hygiene: which operator packets may become commands (transport-free, clock injected).

Every packet a source delivers is ``offer``-ed; it is accepted, or rejected and counted under one reason:

- ``invalid``: beyond what a packet's construction checks (shape, finiteness, unit quaternion): a position farther
  than ``max_position_m`` from the tracking origin, a finger signal outside ``finger_range``;
- ``stale_arrival``: it waited longer than ``max_arrival_age_s`` between arriving and being offered;
- ``stale_device``: its device age exceeds ``max_device_age_s``. The device clock is not the receiver's: with
  ``device_offset_ns`` None the offset is estimated as the smallest (arrival - device) over the last
  ``offset_window`` packets, so the device age is the arrival age plus the latency above the best path seen (a
  packet buffered in the headset or the Wi-Fi); give the offset (0 for a shared clock) to judge absolute latency;
- ``superseded``: it belongs to a stream (sender session) that a newer stream has replaced (an old connection
  still sending after the headset reconnected; two senders for one operator: the newest wins);
- ``duplicate`` / ``out_of_order``: its seq is not above the last accepted one of its stream. A seq lower by at
  least ``seq_restart_gap`` is a sender that restarted without a new stream name, and is accepted (``restarts``);
  skipped seqs are counted in ``missing`` (dropped on the way).

A packet of a new stream starts the sequence and the device-clock offset afresh (``streams`` counts them).

Then ``tick()``, once per control tick, asks the ``TrackingGate`` (``gate.py``) what to do: retarget the newest
accepted pose, bridge a short gap, HOLD the last safe command, or RELEASE the robot to its safe stop.

    hygiene = InputHygiene(HygieneConfig(), clock=time.monotonic_ns)   # the sources' arrival clock
    decision = hygiene.step(source.poll(timeout=dt))                   # offer every packet, then tick
    if decision.inputs is not None: step = retargeter.step(decision.inputs)
"""

from __future__ import annotations

import collections
import time
from typing import Iterable, NamedTuple

import numpy as np

from services.teleop.gate import GATE_COUNTERS, Decision, TrackingGate
from services.teleop.hygiene_config import HygieneConfig
from services.teleop.packet import OperatorPacket
from services.teleop.sources import Clock
from shared.action_layout import SIDES

REJECT_REASONS = ("invalid", "superseded", "stale_arrival", "stale_device", "duplicate", "out_of_order")
MAX_OLD_STREAMS = 16

__all__ = ["REJECT_REASONS", "Decision", "HygieneConfig", "InputHygiene", "OffsetEstimate", "Verdict"]


class Verdict(NamedTuple):
    accepted: bool
    reason: str = ""  # one of REJECT_REASONS when rejected
    detail: str = ""  # the text naming the field or the figure


class OffsetEstimate:
    """Sliding-window minimum of (arrival - device) [ns]: the receiver-clock offset of the fastest recent path."""

    def __init__(self, window: int):
        self.window = window
        self._mins: collections.deque[tuple[int, int]] = collections.deque()  # (index, value), values increasing
        self._i = 0

    def add(self, value: int) -> int:
        while self._mins and self._mins[-1][1] >= value:
            self._mins.pop()
        self._mins.append((self._i, value))
        while self._mins[0][0] <= self._i - self.window:
            self._mins.popleft()
        self._i += 1
        return self._mins[0][1]


class InputHygiene:
    def __init__(self, config: HygieneConfig = HygieneConfig(), clock: Clock = time.monotonic_ns):
        self.config, self.clock = config, clock
        self.counts: collections.Counter[str] = collections.Counter()
        self.gate = TrackingGate(config, self.counts)
        self.last_seq: int | None = None
        self.stream: str | None = None
        self.last_rejection = ""
        self._old_streams: collections.deque[str] = collections.deque(maxlen=MAX_OLD_STREAMS)
        self._offset = OffsetEstimate(config.offset_window)

    def offer(self, packet: OperatorPacket, now_ns: int | None = None) -> Verdict:
        """Judge one packet (in arrival order); an accepted one is handed to the gate."""
        now = self.clock() if now_ns is None else now_ns
        self.counts["offered"] += 1
        verdict = self._judge(packet, now)
        if not verdict.accepted:
            self.counts[verdict.reason] += 1
            self.last_rejection = f"{verdict.reason}: seq {packet.seq}: {verdict.detail}"
            return verdict
        self.counts["accepted"] += 1
        for side in SIDES:
            if not packet.side(side).tracked:
                self.counts[f"untracked_{side}"] += 1
        self.gate.accept(packet)
        return verdict

    def _judge(self, packet: OperatorPacket, now: int) -> Verdict:
        c = self.config
        problem = self._implausible(packet)
        if problem:
            return Verdict(False, "invalid", problem)
        if packet.stream != self.stream:
            if packet.stream in self._old_streams:
                return Verdict(False, "superseded", f"stream {packet.stream!r} was replaced by {self.stream!r}")
            self._new_stream(packet.stream)
        offset = self._offset.add(packet.arrival_ns - packet.device_ns) if c.device_offset_ns is None \
            else c.device_offset_ns
        arrival_age = (now - packet.arrival_ns) * 1e-9
        if arrival_age > c.max_arrival_age_s:
            return Verdict(False, "stale_arrival", f"arrived {arrival_age * 1e3:.1f} ms ago, budget "
                                                   f"{c.max_arrival_age_s * 1e3:.1f} ms")
        device_age = (now - packet.device_ns - offset) * 1e-9
        if device_age > c.max_device_age_s:
            return Verdict(False, "stale_device", f"device age {device_age * 1e3:.1f} ms, budget "
                                                  f"{c.max_device_age_s * 1e3:.1f} ms")
        last = self.last_seq
        if last is not None and packet.seq <= last:
            if packet.seq == last:
                return Verdict(False, "duplicate", f"seq {packet.seq} already accepted")
            if last - packet.seq < c.seq_restart_gap:
                return Verdict(False, "out_of_order", f"seq {packet.seq} after {last}")
            self.counts["restarts"] += 1
        elif last is not None:
            self.counts["missing"] += packet.seq - last - 1
        self.last_seq = packet.seq
        return Verdict(True)

    def _new_stream(self, stream: str) -> None:
        if self.stream is not None:
            self._old_streams.append(self.stream)
        self.counts["streams"] += 1
        self.stream, self.last_seq = stream, None
        self._offset = OffsetEstimate(self.config.offset_window)

    def _implausible(self, packet: OperatorPacket) -> str:
        c = self.config
        for side in SIDES:
            p = packet.side(side)
            dist = float(np.linalg.norm(p.position))
            if dist > c.max_position_m:
                return f"{side}.pos: {dist:.3g} m from the tracking origin, above {c.max_position_m:.3g} m"
            if c.finger_range is not None:
                lo, hi = c.finger_range
                if p.fingers.min() < lo or p.fingers.max() > hi:
                    return f"{side}.fingers: outside [{lo:g}, {hi:g}] (min {p.fingers.min():.3g}, " \
                           f"max {p.fingers.max():.3g})"
        return ""

    def tick(self, now_ns: int | None = None) -> Decision:
        """What to do this control tick (``gate.Decision``)."""
        return self.gate.decide(self.clock() if now_ns is None else now_ns)

    def step(self, packets: Iterable[OperatorPacket], now_ns: int | None = None) -> Decision:
        """Offer ``packets`` (arrival order), then tick, all at one ``now``."""
        now = self.clock() if now_ns is None else now_ns
        for p in packets:
            self.offer(p, now)
        return self.tick(now)

    def rearm(self) -> None:
        """After RELEASE: wait for good input again (the takeover flow decides when to re-engage)."""
        self.gate.rearm()

    def stats(self) -> dict[str, int | str]:
        keys = ("offered", "accepted", *REJECT_REASONS, "streams", "restarts", "missing", "untracked_left",
                "untracked_right", *GATE_COUNTERS)
        out: dict[str, int | str] = {k: self.counts[k] for k in keys}
        out.update({k: v for k, v in sorted(self.counts.items()) if k not in out})
        out["state"] = self.gate.state
        out["last_rejection"] = self.last_rejection
        return out
