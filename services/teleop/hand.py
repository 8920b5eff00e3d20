"""Hand retargeting H_hand, paper eq. (8), Appendix A: finger signals b^finger (1..32 values from a glove or a
controller) -> the 6 normalised Revo2 motor commands in [0, 1], in ``shared.action_layout.HAND_CHANNELS`` order
(thumb_rotation, thumb_flex, index, middle, ring, pinky; 0 = open, 1 = closed).

Per channel c: the mean s_c of the signals listed in ``sources[c]``, calibrated linearly between the operator's
open-hand and closed-hand values and clipped:  m_c = clip((s_c - open_c) / (closed_c - open_c), 0, 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.action_layout import D_HAND, HAND_CHANNELS

MIN_RANGE = 1e-6  # |closed - open| below this cannot be calibrated


@dataclass(frozen=True)
class HandCalibration:
    """Which signals drive each Revo2 channel and the operator's open / closed values of that channel."""

    sources: tuple[tuple[int, ...], ...]  # per channel, the finger-signal indices averaged
    open: tuple[float, ...]
    closed: tuple[float, ...]

    def __post_init__(self):
        for name in ("sources", "open", "closed"):
            if len(getattr(self, name)) != D_HAND:
                raise ValueError(f"{name}: expected {D_HAND} entries ({', '.join(HAND_CHANNELS)}), "
                                 f"got {len(getattr(self, name))}")
        for ch, src, lo, hi in zip(HAND_CHANNELS, self.sources, self.open, self.closed):
            if not src or min(src) < 0:
                raise ValueError(f"sources[{ch}]: needs at least one signal index >= 0, got {src}")
            if not (np.isfinite(lo) and np.isfinite(hi)) or abs(hi - lo) < MIN_RANGE:
                raise ValueError(f"closed[{ch}]: open {lo} and closed {hi} must be finite and differ")
        weights = np.zeros((D_HAND, self.n_signals))
        for c, src in enumerate(self.sources):
            weights[c, list(src)] = 1.0 / len(src)
        object.__setattr__(self, "_weights", weights)
        object.__setattr__(self, "_open", np.asarray(self.open, float))
        object.__setattr__(self, "_span", np.asarray(self.closed, float) - np.asarray(self.open, float))

    @property
    def n_signals(self) -> int:
        """How many finger signals this calibration reads (at least)."""
        return 1 + max(max(s) for s in self.sources)

    @classmethod
    def glove(cls) -> "HandCalibration":
        """Six signals already in channel order, 0 = open and 1 = closed."""
        return cls(tuple((c,) for c in range(D_HAND)), (0.0,) * D_HAND, (1.0,) * D_HAND)

    @classmethod
    def controller(cls) -> "HandCalibration":
        """Two controller signals (0 = trigger, 1 = grip, both 0..1): the trigger flexes the thumb and index,
        the grip closes middle, ring and pinky and turns the thumb in (a power grasp)."""
        return cls(((1,), (0,), (0,), (1,), (1,), (1,)), (0.0,) * D_HAND, (1.0,) * D_HAND)

    @classmethod
    def from_samples(cls, open_signals, closed_signals, sources) -> "HandCalibration":
        """The operator holds the hand open, then closed: per channel the mean signal of each (averaged over
        the samples given, (n_samples, n_signals) or (n_signals,))."""
        lo = np.atleast_2d(np.asarray(open_signals, float)).mean(axis=0)
        hi = np.atleast_2d(np.asarray(closed_signals, float)).mean(axis=0)
        need = 1 + max(max(s) for s in sources)
        for name, v in (("open_signals", lo), ("closed_signals", hi)):
            if v.size < need:
                raise ValueError(f"{name}: {v.size} signals, the sources read index {need - 1}")
        return cls(tuple(tuple(s) for s in sources), tuple(float(lo[list(s)].mean()) for s in sources),
                   tuple(float(hi[list(s)].mean()) for s in sources))


def hand_retarget(fingers, calibration: HandCalibration) -> np.ndarray:
    """H_hand(b^finger), paper eq. (8), Appendix A: (n,) finger signals -> (6,) motor commands in [0, 1]."""
    b = np.asarray(fingers, float).reshape(-1)
    n = calibration.n_signals
    if b.size < n:
        raise ValueError(f"fingers: {b.size} signals, the hand calibration reads {n}")
    if not np.all(np.isfinite(b[:n])):
        raise ValueError("fingers: contains NaN or inf")
    s = calibration._weights @ b[:n]
    return np.clip((s - calibration._open) / calibration._span, 0.0, 1.0)
