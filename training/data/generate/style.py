"""A human's own way of doing what the expert's plan does: speed, a varying pace, hesitations, a lead-in, small
deviations of the hands (largest while a hand moves, smaller where it is still), a personal finger closure; then the tracker's imperfections (``services.teleop.synthetic``).

``HumanStyle`` holds the ranges; ``StyleDraw`` one person's values (seeded). ``styled(trajectory, draw)`` returns
the palm motion the person's hands make (an ``ExpertTrajectory`` on the human's clock, what the avatar shows);
``pose_stream(trajectory, synthetic_config, seed)`` what the tracker reports of it (noise, drops, tracking loss).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.synthetic import SyntheticConfig, synthesize
from shared import action_layout as al


@dataclass(frozen=True)
class HumanStyle:
    speed: tuple[float, float] = (0.7, 1.25)  # pace relative to the expert (1 = the same)
    pace_wobble: float = 0.25  # relative amplitude of a slow pace modulation
    hesitations_per_10s: float = 1.5  # pauses (the hands hold) at random moments
    hesitation_s: tuple[float, float] = (0.25, 0.9)
    lead_in_s: tuple[float, float] = (0.3, 1.0)  # the hands rest before the task starts, and after it ends
    offset_m: float = 0.008  # smooth deviation of each hand from the expert's path (per axis)
    offset_rad: float = 0.06  # and of its orientation
    still_deviation: float = 0.3  # fraction of those deviations kept where the hand is still (rest, pauses, targets)
    deviation_speed_mps: float = 0.05  # palm speed from which the full deviation applies
    finger_gain: tuple[float, float] = (0.85, 1.05)  # a person closes the hand a little more or less

    def __post_init__(self):
        if not 0 < self.speed[0] <= self.speed[1] or not 0 <= self.pace_wobble < 1:
            raise ValueError("speed: 0 < low <= high; pace_wobble in [0, 1)")
        if not 0 <= self.still_deviation <= 1 or not self.deviation_speed_mps > 0:
            raise ValueError("still_deviation: in [0, 1]; deviation_speed_mps: > 0")


@dataclass(frozen=True)
class StyleDraw:
    speed: float
    wobble_hz: float
    wobble_phase: float
    pauses: tuple[tuple[float, float], ...]  # (start, length) in expert time [s]
    lead_in_s: float
    lead_out_s: float
    offset_freq: tuple[float, ...]
    offset_phase: tuple[float, ...]
    finger_gain: float
    seed: int

    @classmethod
    def sample(cls, style: HumanStyle, duration_s: float, seed: int) -> "StyleDraw":
        rng = np.random.default_rng([seed, 71])
        n = rng.poisson(style.hesitations_per_10s * duration_s / 10.0)
        pauses = tuple(sorted((float(rng.uniform(0.1, 0.95) * duration_s), float(rng.uniform(*style.hesitation_s)))
                              for _ in range(n)))
        return cls(float(rng.uniform(*style.speed)), float(rng.uniform(0.05, 0.3)), float(rng.uniform(0, 2 * np.pi)),
                   pauses, float(rng.uniform(*style.lead_in_s)), float(rng.uniform(*style.lead_in_s)),
                   tuple(rng.uniform(0.08, 0.35, 12).tolist()), tuple(rng.uniform(0, 2 * np.pi, 12).tolist()),
                   float(rng.uniform(*style.finger_gain)), int(seed))

    def as_meta(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in ("offset_freq", "offset_phase")}


def time_map(draw: StyleDraw, duration_s: float, dt: float, wobble: float) -> np.ndarray:
    """Expert time at each human frame k * dt: held during the lead-in, the pauses and the lead-out."""
    out, t, tau = [], 0.0, 0.0
    pauses = [list(p) for p in draw.pauses]  # [expert time it starts at, human seconds left]
    while t < duration_s:
        out.append(t)
        tau += dt
        if tau < draw.lead_in_s:
            continue
        if pauses and t >= pauses[0][0]:
            pauses[0][1] -= dt
            if pauses[0][1] <= 0:
                pauses.pop(0)
            continue
        rate = draw.speed * (1.0 + wobble * np.sin(2 * np.pi * draw.wobble_hz * tau + draw.wobble_phase))
        t = min(t + rate * dt, duration_s)
    out += [duration_s] * (1 + int(round(draw.lead_out_s / dt)))
    return np.asarray(out)


def deviation_scale(positions: np.ndarray, dt: float, style: HumanStyle, window_s: float = 0.5) -> np.ndarray:
    """How much of the style's deviation a hand shows at each sample: ``still_deviation`` where it is still, rising
    linearly to 1 at ``deviation_speed_mps`` of palm speed, averaged over ``window_s`` so that it changes smoothly.
    A person's hand wanders from a path while it moves (variability grows with the movement) and settles where the
    task pins it: resting, paused, at a grasp (docs/action_alignment_study.md)."""
    v = np.r_[0.0, np.linalg.norm(np.diff(positions, axis=0), axis=1) / dt]
    raw = style.still_deviation + (1.0 - style.still_deviation) * np.minimum(1.0, v / style.deviation_speed_mps)
    n = max(1, int(round(window_s / dt)))
    return np.convolve(np.pad(raw, (n // 2, n - 1 - n // 2), mode="edge"), np.ones(n) / n, mode="valid")


def styled(trajectory: ExpertTrajectory, draw: StyleDraw, style: HumanStyle = HumanStyle(),
           dt: float = al.CONTROL_DT) -> ExpertTrajectory:
    """The person's hand motion for the expert's plan, sampled every ``dt`` on the person's clock; the smooth
    deviations scaled by ``deviation_scale`` of the hand's own speed."""
    times = time_map(draw, trajectory.duration, dt, style.pace_wobble)
    tau = np.arange(len(times)) * dt
    f, ph = np.asarray(draw.offset_freq).reshape(2, 6), np.asarray(draw.offset_phase).reshape(2, 6)
    pos, rot, hand = {}, {}, {}
    for i, side in enumerate(al.SIDES):
        wave = np.sin(2 * np.pi * f[i][None, :] * tau[:, None] + ph[i][None, :])  # (K, 6)
        wave -= wave[:1]  # no deviation at the start: the hands begin where the expert's do (the calibration pose)
        samples = [trajectory.at(side, t) for t in times]
        path = np.array([p for p, _, _ in samples])
        wave *= deviation_scale(path, dt, style)[:, None]
        pos[side] = path + style.offset_m * wave[:, :3]
        rot[side] = np.array([r @ pin.exp3(style.offset_rad * w) for (_, r, _), w in zip(samples, wave[:, 3:])])
        hand[side] = np.clip(np.array([h for _, _, h in samples]) * draw.finger_gain, 0.0, 1.0)
    return ExpertTrajectory(dt, pos, rot, hand)


def pose_stream(trajectory: ExpertTrajectory, config: SyntheticConfig, seed: int) -> dict:
    """What the tracker reports (``synthesize``: noise, tracking loss, drops): arrays on the device clock [s]."""
    em = [e for e in synthesize(trajectory, config, seed) if not e.dropped]
    p0 = em[0].packet.device_ns
    out = {"pose_t": np.array([(e.packet.device_ns - p0) * 1e-9 for e in em])}
    for key, attr in (("wrist_pos", "position"), ("wrist_quat", "quat_wxyz"), ("tracked", "tracked"),
                      ("fingers", "fingers")):
        out[key] = {s: np.array([getattr(getattr(e.packet, s), attr) for e in em]) for s in al.SIDES}
    return out
