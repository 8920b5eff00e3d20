"""``HygieneConfig``: the budgets of input hygiene (``hygiene.py``) and of the tracking gate (``gate.py``).

Defaults for 90 Hz input into a 30 Hz robot: a packet may wait 50 ms in the queue and arrive 100 ms later than the
fastest recent path; gaps up to 100 ms (9 packets) are bridged; after 1 s without tracking the robot is released
(the robot runtime's own watchdog holds after 0.1 s without a fresh command and safe-stops after 1 s: during
HOLD teleop keeps re-sending the last safe command, so the robot stays where teleop left it, then teleop hands it
back explicitly; if teleop itself dies, the watchdog does the same).
"""

from __future__ import annotations

from dataclasses import dataclass

from shared.action_layout import SIDES


@dataclass(frozen=True)
class HygieneConfig:
    max_arrival_age_s: float = 0.05  # between arrival and being offered
    max_device_age_s: float = 0.1  # arrival age + latency above the best recent path (or absolute, see below)
    device_offset_ns: int | None = None  # receiver clock - device clock; None: estimated (sliding minimum)
    offset_window: int = 512  # packets in the offset estimate's window (~6 s at 90 Hz; follows clock drift)
    seq_restart_gap: int = 1000  # a seq this far below the last accepted one (same stream): the sender restarted
    max_position_m: float = 5.0  # |pos| from the tracking origin above this is a tracker glitch
    finger_range: tuple[float, float] | None = None  # accepted finger-signal range (None: any finite value)
    gap_budget_s: float = 0.1  # a required side untracked or silent up to this long is bridged
    extrapolate: bool = True  # bridge by constant-velocity extrapolation (False: hold the last pose)
    max_extrapolation_s: float = 0.05  # extrapolate at most this far past the last sample, then hold
    release_after_s: float = 1.0  # HOLD for this long since the last tracked sample, then RELEASE
    recover_packets: int = 3  # consecutive fully tracked packets needed to go (back) live
    required_sides: tuple[str, ...] = SIDES  # sides whose loss holds / releases the robot

    def __post_init__(self):
        for name in ("max_arrival_age_s", "max_device_age_s", "max_position_m", "gap_budget_s", "release_after_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.max_extrapolation_s < 0.0:
            raise ValueError(f"max_extrapolation_s: must be >= 0, got {self.max_extrapolation_s}")
        if self.release_after_s <= self.gap_budget_s:
            raise ValueError(f"release_after_s: must exceed gap_budget_s ({self.gap_budget_s}), "
                             f"got {self.release_after_s}")
        for name in ("offset_window", "seq_restart_gap", "recover_packets"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if not self.required_sides or any(s not in SIDES for s in self.required_sides):
            raise ValueError(f"required_sides: a non-empty subset of {SIDES}, got {self.required_sides}")
        if self.finger_range is not None and not self.finger_range[0] < self.finger_range[1]:
            raise ValueError(f"finger_range: expected (low, high) with low < high, got {self.finger_range}")
