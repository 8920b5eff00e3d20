"""The synthetic operator: a scripted expert's trajectory sent as a person with an XR controller and a glove would
(transport-free; an ``InputSource``, or published on the bus with ``zenoh_source.publish_packet``).

``synthesize(trajectory, config, seed)`` samples the trajectory (``expert_replay.ExpertTrajectory``) at
``rate_hz`` and makes one packet per sample, everything seeded (one random stream per effect, so changing one
figure does not change the others' draws):

- tracker noise: Gaussian on the controller position (``position_noise_m`` per axis), on its orientation (a
  rotation vector, ``rotation_noise_rad`` per axis) and on the finger signals (``finger_noise``);
- latency and jitter: arrival = sample time + ``latency_s`` + an exponential extra of mean ``jitter_s``;
- reordering: with ``reorder_prob`` a packet is held back ``reorder_delay_s`` more (it arrives after later ones);
- drops: with ``drop_prob`` a packet never arrives;
- tracking loss: per side, events at ``loss_rate_hz`` (Poisson) lasting exponential(``loss_duration_s``): the
  side is sent untracked at its last pose;
- the device clock: stamps run ``clock_offset_s`` ahead of the receiver's clock.

``SYNTHETIC_CONFIGS`` names "clean", "realistic" and "harsh"; ``get_synthetic_config(name)`` lists them on a miss.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping, NamedTuple

import numpy as np
import pinocchio as pin

from services.teleop.expert_replay import ExpertTrajectory, OperatorGeometry, hand_signals
from services.teleop.hand import HandCalibration
from services.teleop.packet import OperatorPacket, SidePacket
from services.teleop.poses import matrix_to_quat
from services.teleop.sources import Clock, InputSource
from shared.action_layout import SIDES

STREAMS = ("position", "rotation", "fingers", "latency", "reorder", "drop", "loss_left", "loss_right")


@dataclass(frozen=True)
class SyntheticConfig:
    rate_hz: float = 90.0
    position_noise_m: float = 0.0
    rotation_noise_rad: float = 0.0
    finger_noise: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    reorder_prob: float = 0.0
    reorder_delay_s: float = 0.03
    drop_prob: float = 0.0
    loss_rate_hz: float = 0.0
    loss_duration_s: float = 0.3
    clock_offset_s: float = 0.0
    hand: str = "glove"  # finger-signal layout: "glove" (6 signals) or "controller" (trigger, grip)
    geometry: OperatorGeometry = field(default_factory=OperatorGeometry)

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz: must be > 0, got {self.rate_hz}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_prob") and not 0.0 <= v < 1.0:
                raise ValueError(f"{f.name}: must be in [0, 1), got {v}")
            elif isinstance(v, float) and f.name != "clock_offset_s" and not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{f.name}: must be finite and >= 0, got {v}")
        if self.hand not in ("glove", "controller"):
            raise ValueError(f"hand: expected 'glove' or 'controller', got {self.hand!r}")

    @property
    def calibration(self) -> HandCalibration:
        """The hand calibration that reads these signals back (``RetargetConfig(hands=...)``)."""
        return HandCalibration.glove() if self.hand == "glove" else HandCalibration.controller()


SYNTHETIC_CONFIGS: dict[str, SyntheticConfig] = {
    "clean": SyntheticConfig(),
    # a consumer headset over Wi-Fi: ~1 mm / 0.5 deg tracker noise, 15 ms latency + 3 ms jitter, 1 % drops
    "realistic": SyntheticConfig(position_noise_m=1e-3, rotation_noise_rad=0.008, finger_noise=0.01,
                                 latency_s=0.015, jitter_s=0.003, reorder_prob=0.005, drop_prob=0.01,
                                 loss_rate_hz=0.02, loss_duration_s=0.2, clock_offset_s=12.5),
    # a congested link and a flaky tracker: holds happen, a release now and then (a loss > 1 s)
    "harsh": SyntheticConfig(position_noise_m=4e-3, rotation_noise_rad=0.03, finger_noise=0.05, latency_s=0.04,
                             jitter_s=0.008, reorder_prob=0.03, drop_prob=0.08, loss_rate_hz=0.1,
                             loss_duration_s=0.4, clock_offset_s=-3.25),
}


def get_synthetic_config(name: str) -> SyntheticConfig:
    try:
        return SYNTHETIC_CONFIGS[name]
    except KeyError:
        raise KeyError(f"unknown synthetic operator config {name!r}; valid: {', '.join(SYNTHETIC_CONFIGS)}") from None


class Emission(NamedTuple):
    packet: OperatorPacket  # as sent (noisy; device and arrival stamps)
    clean: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # per side, noiseless (x^c, Q^c, fingers)
    dropped: bool
    reordered: bool


def loss_intervals(duration: float, rate_hz: float, mean_s: float, rng: np.random.Generator) -> list[tuple]:
    """Tracking-loss intervals [start, end) in [0, duration]: Poisson starts, exponential lengths."""
    out, t = [], 0.0
    while rate_hz > 0:
        t += rng.exponential(1.0 / rate_hz)
        if t >= duration:
            break
        end = t + rng.exponential(mean_s)
        out.append((t, end))
        t = end
    return out


def synthesize(trajectory: ExpertTrajectory, config: SyntheticConfig, seed: int = 0, *, start_ns: int = 0,
               operator_id: str = "synthetic", stream: str | None = None,
               buttons: Callable[[float], Mapping[str, float]] | None = None) -> list[Emission]:
    """Every packet of the trajectory in device (seq) order; ``start_ns``: the receiver-clock time of sample 0."""
    c = config
    rng = {name: np.random.default_rng([seed, i]) for i, name in enumerate(STREAMS)}
    n = int(math.floor(trajectory.duration * c.rate_hz + 1e-9)) + 1
    device0 = start_ns + int(round(c.clock_offset_s * 1e9))
    if device0 < 0:
        raise ValueError(f"clock_offset_s: device stamps would be negative (start_ns {start_ns})")
    losses = {s: loss_intervals(trajectory.duration, c.loss_rate_hz, c.loss_duration_s, rng[f"loss_{s}"])
              for s in SIDES}
    stream = f"synthetic-{seed}" if stream is None else stream
    last: dict[str, tuple] = {}
    out = []
    for k in range(n):
        t = k / c.rate_hz
        sides, clean = {}, {}
        for side in SIDES:
            pos, rot, hand = trajectory.at(side, t)
            x_c, q_c = c.geometry.controller(pos, rot)
            b = hand_signals(hand, c.calibration)
            clean[side] = (x_c, q_c, b)
            noisy = (x_c + rng["position"].normal(0.0, c.position_noise_m, 3) if c.position_noise_m else x_c,
                     q_c @ pin.exp3(rng["rotation"].normal(0.0, c.rotation_noise_rad, 3))
                     if c.rotation_noise_rad else q_c,
                     b + rng["fingers"].normal(0.0, c.finger_noise, b.shape) if c.finger_noise else b)
            lost = any(a <= t < e for a, e in losses[side]) and side in last
            x, q, f = last[side] if lost else noisy
            last[side] = (x, q, f)
            sides[side] = SidePacket(x, matrix_to_quat(q), not lost, f, side=side)
        latency = c.latency_s + (rng["latency"].exponential(c.jitter_s) if c.jitter_s else 0.0)
        reordered = bool(rng["reorder"].random() < c.reorder_prob)
        dropped = bool(rng["drop"].random() < c.drop_prob)
        arrival = start_ns + int(round((t + latency + (c.reorder_delay_s if reordered else 0.0)) * 1e9))
        packet = OperatorPacket(operator_id, k, device0 + int(round(t * 1e9)), arrival, sides["left"],
                                sides["right"], dict(buttons(t)) if buttons else {}, "synthetic", stream)
        out.append(Emission(packet, clean, dropped, reordered))
    return out


class SyntheticOperator(InputSource):
    """``synthesize`` as an ``InputSource``: each packet is delivered once the clock passes its arrival time.

    ``clock`` is the receiver clock (the hygiene's); ``sleep`` is how ``poll(timeout)`` waits (a test's manual
    clock advances itself there). ``config`` is a ``SyntheticConfig`` or a name in ``SYNTHETIC_CONFIGS``.
    """

    def __init__(self, trajectory: ExpertTrajectory, config: SyntheticConfig | str = "realistic", seed: int = 0,
                 *, clock: Clock = time.monotonic_ns, sleep: Callable[[float], None] = time.sleep,
                 start_ns: int | None = None, operator_id: str = "synthetic",
                 buttons: Callable[[float], Mapping[str, float]] | None = None):
        self.config = get_synthetic_config(config) if isinstance(config, str) else config
        self.clock, self.sleep, self.seed = clock, sleep, seed
        self.name = f"synthetic:{operator_id}"
        self.start_ns = clock() if start_ns is None else start_ns
        self.emissions = synthesize(trajectory, self.config, seed, start_ns=self.start_ns, operator_id=operator_id,
                                    buttons=buttons)
        self._arrivals = sorted((e.packet for e in self.emissions if not e.dropped), key=lambda p: p.arrival_ns)
        self._next = 0

    @property
    def done(self) -> bool:
        """Every packet that was not dropped has been delivered."""
        return self._next >= len(self._arrivals)

    def poll(self, timeout: float = 0.0) -> list[OperatorPacket]:
        now = self.clock()
        if not self.done and self._arrivals[self._next].arrival_ns > now and timeout > 0:
            self.sleep(min(timeout, (self._arrivals[self._next].arrival_ns - now) * 1e-9))
            now = self.clock()
        start = self._next
        while self._next < len(self._arrivals) and self._arrivals[self._next].arrival_ns <= now:
            self._next += 1
        return self._arrivals[start:self._next]

    def stats(self) -> dict[str, int | str]:
        return {"scheduled": len(self.emissions), "dropped": sum(e.dropped for e in self.emissions),
                "reordered": sum(e.reordered for e in self.emissions), "delivered": self._next,
                "pending": len(self._arrivals) - self._next, "skipped": self._skipped}
