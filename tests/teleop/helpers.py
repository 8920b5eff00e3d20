"""Helpers for the input-source and hygiene tests: a manual nanosecond clock and hand-made packets."""

from __future__ import annotations

import numpy as np

from services.teleop.packet import OperatorPacket, SidePacket

MS = 1_000_000  # ns
T0 = 1_000 * 1_000 * MS  # the manual clock starts at 1000 s


class ManualClock:
    """Nanoseconds, advanced by hand (``advance``) or by ``sleep`` (what a source's ``poll(timeout)`` calls)."""

    def __init__(self, t_ns: int = T0):
        self.t = t_ns

    def __call__(self) -> int:
        return self.t

    def advance(self, ms: float) -> int:
        self.t += int(round(ms * MS))
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += int(round(seconds * 1e9))


def side(pos=(0.3, 0.2, 1.0), quat=(1.0, 0.0, 0.0, 0.0), tracked=True, fingers=(0.1,) * 6, name="side"):
    return SidePacket(np.asarray(pos, float), np.asarray(quat, float), tracked, np.asarray(fingers, float), name)


def packet(seq: int, arrival_ns: int, device_ns: int | None = None, *, left=None, right=None, stream: str = "s1",
           buttons=None) -> OperatorPacket:
    """A packet; the device clock equals the receiver clock 5 ms before arrival unless ``device_ns`` is given."""
    return OperatorPacket("op1", seq, arrival_ns - 5 * MS if device_ns is None else device_ns, arrival_ns,
                          left or side(name="left"), right or side((0.3, -0.2, 1.0), name="right"),
                          buttons or {}, "test", stream)
