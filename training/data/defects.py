"""Defect injectors: the faults the curation filters exist for (paper Appendix "Dataset Curation and Diversity"),
put into a clean ``HumanRecording`` so a test or a curation report can compare what was removed with what was put in.

Each injector returns a new recording (the input is left untouched) and appends its ground truth to
``meta["defects"]``: ``{"kind", "filter", "span": [t0, t1], "ruined": [[a, b], ...], ...}``: ``span`` is the event
on the recording's clock, ``ruined`` the closed time spans whose timeline stamps the event makes invalid under the
given ``CurationConfig`` (for a walk: the walk with its margins; for a dropout / blur / hidden hands: the times whose
nearest sample is affected; for a timestamp fault: the part of the hole farther than the tolerance from both sides).
Overlapping events make their ground truth approximate; the hands-out-of-view ground truth is every hidden frame,
although the paper's 90 % rule keeps short hidden spans inside long clips.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from shared.action_layout import SIDES
from training.data.curation_config import CurationConfig
from training.data.curation_filters import EPS, laplacian_sharpness
from training.data.recording import HumanRecording

POSE_KEYS = ("wrist_pos", "wrist_quat", "tracked", "fingers")
VIDEO_KEYS = ("hands_visible", "head_pos", "head_quat", "sharpness")


@dataclass(frozen=True)
class DefectRates:
    """The mix ``inject_defects`` draws: events per minute of recording (Poisson) and ranges (uniform) per kind."""

    jitter_sigma_s: float = 0.002  # every timestamp of both streams, clipped to 2 sigma
    clock_jumps_per_min: float = 0.25
    clock_jump_s: tuple[float, float] = (0.05, 0.15)  # forward clock jumps, beyond the 20 / 25 ms tolerances
    gaps_per_min: float = 0.5
    gap_s: tuple[float, float] = (0.1, 0.6)  # samples lost by one stream
    walks_per_min: float = 0.5
    walk_m: tuple[float, float] = (1.0, 3.0)  # out and back: the farthest point
    walk_speed_mps: tuple[float, float] = (0.8, 1.5)
    walk_hidden_p: float = 0.5  # chance that the hands leave the view while walking
    blurs_per_min: float = 0.5
    blur_s: tuple[float, float] = (0.3, 1.5)
    blur_sigma: tuple[float, float] = (1.0, 3.0)  # cv2.GaussianBlur sigma [px] when the recording has frames
    blur_factor: float = 0.1  # the sharpness drop when it has none
    out_of_view_per_min: float = 0.5
    out_of_view_s: tuple[float, float] = (1.0, 4.0)
    dropouts_per_min: float = 1.0
    dropout_s: tuple[float, float] = (0.2, 1.5)
    dropout_both_p: float = 0.3  # chance that both hands lose tracking

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if len(vals) not in (1, 2) or not all(isinstance(x, (int, float)) and math.isfinite(x) and x >= 0
                                                  for x in vals):
                raise ValueError(f"DefectRates.{f.name}: expected non-negative finite number(s), got {v!r}")
            if isinstance(v, tuple) and (len(v) != 2 or v[0] > v[1]):
                raise ValueError(f"DefectRates.{f.name}: expected a (low, high) range, got {v!r}")
        for name in ("walk_hidden_p", "dropout_both_p", "blur_factor"):
            if getattr(self, name) > 1:
                raise ValueError(f"DefectRates.{name}: expected within [0, 1], got {getattr(self, name)!r}")
        if self.walk_speed_mps[0] <= 0 or self.walk_m[0] <= 0:
            raise ValueError("DefectRates.walk_speed_mps / walk_m: expected > 0")

    @classmethod
    def from_dict(cls, raw: dict) -> "DefectRates":
        """From plain values (JSON, a command line): ranges as 2-item lists; an unknown key names itself."""
        names = {f.name for f in dataclasses.fields(cls)}
        for k in raw:
            if k not in names:
                raise ValueError(f"DefectRates.{k}: unknown field (valid: {sorted(names)})")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})

    @classmethod
    def none(cls) -> "DefectRates":
        """No defects at all (every rate 0)."""
        return cls(**{f.name: 0.0 for f in dataclasses.fields(cls) if f.name.endswith("_per_min")}, jitter_sigma_s=0.0)


def _copy(rec: HumanRecording) -> dict:
    d = {f.name: getattr(rec, f.name) for f in dataclasses.fields(rec)}
    for k in ("pose_t", "video_t") + VIDEO_KEYS:
        d[k] = np.array(d[k])
    for k in POSE_KEYS:
        d[k] = {s: np.array(v) for s, v in d[k].items()}
    d["frames"] = {c: np.array(v) for c, v in d["frames"].items()}
    d["meta"] = {**rec.meta, "defects": [dict(x) for x in rec.meta.get("defects", [])]}
    return d


def _record(d: dict, **record) -> None:
    d["meta"]["defects"].append({k: ([[float(a), float(b)] for a, b in v] if k == "ruined" else
                                     [float(x) for x in v] if k == "span" else v) for k, v in record.items()})


def _finish(d: dict, **record) -> HumanRecording:
    _record(d, **record)
    return HumanRecording(**d)


def _bounds(d: dict) -> tuple[float, float]:
    return min(d["video_t"][0], d["pose_t"][0]), max(d["video_t"][-1], d["pose_t"][-1])


def _cells(d: dict, times: np.ndarray, sel: np.ndarray) -> list[tuple[float, float]]:
    """The times whose nearest sample (ties to the earlier) is a selected one: per run of selected samples."""
    lo, hi = _bounds(d)
    out = []
    m = np.concatenate([[False], sel, [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    for a, b in zip(edges[0::2], edges[1::2]):
        left = lo if a == 0 else (times[a - 1] + times[a]) / 2 + 2 * EPS
        right = hi if b == len(times) else (times[b - 1] + times[b]) / 2
        out.append((left, right))
    return out


def _holes(times: np.ndarray, tol: float, where: np.ndarray) -> list[tuple[float, float]]:
    """The times farther than ``tol`` from both samples around each gap ``k`` (between k-1 and k) in ``where``."""
    return [(times[k - 1] + tol + 2 * EPS, times[k] - tol - 2 * EPS) for k in where
            if times[k] - times[k - 1] > 2 * tol + 4 * EPS]


def _stream(stream: str, config: CurationConfig) -> tuple[str, tuple[str, ...], float]:
    if stream not in ("pose", "video"):
        raise ValueError(f"stream: expected 'pose' or 'video', got {stream!r}")
    return (("pose_t", POSE_KEYS, config.max_pose_error_s) if stream == "pose" else
            ("video_t", VIDEO_KEYS, config.max_video_error_s))


def inject_jitter(rec: HumanRecording, rng: np.random.Generator, sigma_s: float,
                  config: CurationConfig = CurationConfig()) -> HumanRecording:
    """Gaussian noise on every timestamp of both streams, clipped to 2 sigma and below half the sample spacing
    (the order stays); ruins only the stamps of any hole it opens beyond the tolerances (none at a few ms).
    Records one defect per stream (``pose_jitter``, ``video_jitter``)."""
    d = _copy(rec)
    for stream in ("pose", "video"):
        key, _, tol = _stream(stream, config)
        t = d[key]
        ruined = []
        if len(t) >= 2:
            clip = min(2 * sigma_s, 0.45 * float(np.min(np.diff(t))))
            new = t + np.clip(rng.normal(0.0, sigma_s, len(t)), -clip, clip)
            opened = np.flatnonzero((np.diff(new) > 2 * tol) & (np.diff(t) <= 2 * tol)) + 1
            ruined = _holes(new, tol, opened)
            d[key] = new
        _record(d, kind=f"{stream}_jitter", filter=f"{stream}_timestamp", span=(t[0], t[-1]) if len(t) else (0, 0),
                ruined=ruined, sigma_s=sigma_s)
    return HumanRecording(**d)


def _keep(d: dict, stream: str, keep: np.ndarray) -> None:
    """Keep only the ``keep`` samples of one stream (every array of it, frames included)."""
    key, keys, _ = _stream(stream, CurationConfig())
    d[key] = d[key][keep]
    for name in keys:
        d[name] = {s: v[keep] for s, v in d[name].items()} if stream == "pose" else d[name][keep]
    if stream == "video":
        d["frames"] = {c: v[keep] for c, v in d["frames"].items()}


def inject_clock_jump(rec: HumanRecording, rng: np.random.Generator, stream: str, at: float, jump_s: float,
                      config: CurationConfig = CurationConfig()) -> HumanRecording:
    """The stream's clock jumps forward by ``jump_s`` at ``at``: later samples are stamped late (those stamped past
    the recording's end are lost), which leaves a hole: what the paper's nearest-neighbour check sees. The samples
    after it stay misaligned by ``jump_s``, which no timestamp check can see."""
    d = _copy(rec)
    key, _, tol = _stream(stream, config)
    t = d[key]
    k = int(np.searchsorted(t, at))
    if not 0 < k < len(t) or t[k] + jump_s > t[-1]:
        raise ValueError(f"at: expected a jump of {jump_s} s within the {stream} stream, got {at}")
    shifted = np.concatenate([t[:k], t[k:] + jump_s])
    d[key] = shifted
    _keep(d, stream, shifted <= t[-1] + EPS)
    return _finish(d, kind=f"{stream}_clock_jump", filter=f"{stream}_timestamp", span=(d[key][k - 1], d[key][k]),
                   ruined=_holes(d[key], tol, [k]), jump_s=jump_s)


def inject_stream_gap(rec: HumanRecording, rng: np.random.Generator, stream: str, t0: float, dur: float,
                      config: CurationConfig = CurationConfig()) -> HumanRecording:
    """The stream loses its samples in (t0, t0 + dur) (a stall, dropped frames); the first and last stay."""
    d = _copy(rec)
    key, _, tol = _stream(stream, config)
    drop = (d[key] > t0) & (d[key] < t0 + dur)
    drop[[0, -1]] = False
    _keep(d, stream, ~drop)
    k = int(np.searchsorted(d[key], t0 + dur))
    return _finish(d, kind=f"{stream}_gap", filter=f"{stream}_timestamp", span=(t0, t0 + dur),
                   ruined=_holes(d[key], tol, [k] if drop.any() else []))


def inject_walking(rec: HumanRecording, rng: np.random.Generator, t0: float, distance_m: float, speed_mps: float,
                   hide_hands: bool = False, config: CurationConfig = CurationConfig()) -> HumanRecording:
    """A walk out and back from ``t0``: the head (and the wrists with it) goes ``distance_m`` away horizontally
    along a random direction at ``speed_mps`` and returns, with a step bob; start, turn and end fall on video
    frames. Ruins the walk with its margins when it is locomotion by the config (long and far enough)."""
    d = _copy(rec)
    vt = d["video_t"]
    half = max(1, int(round(distance_m / speed_mps / float(np.median(np.diff(vt))))))
    i0 = int(np.argmin(np.abs(vt - t0)))
    i2 = i0 + 2 * half
    if i2 >= len(vt):
        raise ValueError(f"t0: a {2 * half}-frame walk from {t0} s does not fit the recording")
    ta, tm, tb = vt[i0], vt[i0 + half], vt[i2]
    up = config.vertical_axis
    flat = [a for a in range(3) if a != up]
    angle = rng.uniform(0, 2 * np.pi)
    direction = np.zeros(3)
    direction[flat] = np.cos(angle), np.sin(angle)

    def offset(t: np.ndarray) -> np.ndarray:
        reach = np.interp(t, [ta, tm, tb], [0.0, distance_m, 0.0])
        bob = np.where((t > ta) & (t < tb), 0.02 * np.sin(2 * np.pi * 2.0 * (t - ta)), 0.0)
        return reach[:, None] * direction + bob[:, None] * np.eye(3)[up]

    d["head_pos"] = d["head_pos"] + offset(vt)
    d["wrist_pos"] = {s: v + offset(d["pose_t"]) for s, v in d["wrist_pos"].items()}
    if hide_hands:
        d["hands_visible"] = d["hands_visible"] & ~((vt >= ta) & (vt <= tb))
    slowest = distance_m / max(tm - ta, tb - tm)
    walk = (tb - ta >= config.locomotion_min_s - EPS and distance_m >= config.locomotion_min_m - EPS
            and slowest > config.locomotion_speed_mps)
    m = config.locomotion_margin_s
    return _finish(d, kind="walking", filter="locomotion", span=(ta, tb), ruined=[(ta - m, tb + m)] if walk else [],
                   distance_m=distance_m, speed_mps=float(slowest), hide_hands=bool(hide_hands))


def inject_blur(rec: HumanRecording, rng: np.random.Generator, t0: float, dur: float, sigma: float = 3.0,
                factor: float = 0.1, config: CurationConfig = CurationConfig()) -> HumanRecording:
    """Blur the video frames in [t0, t0 + dur]: with frames, cv2.GaussianBlur and the sharpness scaled by the
    measured drop of the Laplacian variance; without, the sharpness times ``factor``. Ruins the frames whose
    sharpness fell below ``config.blur_ratio`` of their own."""
    d = _copy(rec)
    vt = d["video_t"]
    sel = np.flatnonzero((vt >= t0) & (vt <= t0 + dur))
    drop = np.full(len(sel), float(factor))
    if d["frames"]:
        ratios = []
        for cam, frames in d["frames"].items():
            before = np.array([laplacian_sharpness(frames[i]) for i in sel])
            for i in sel:
                frames[i] = cv2.GaussianBlur(frames[i], (0, 0), sigma)
            after = np.array([laplacian_sharpness(frames[i]) for i in sel])
            ratios.append(np.where(before > 0, after / np.maximum(before, 1e-12), 1.0))
        drop = np.mean(ratios, axis=0)
    before = d["sharpness"][sel].copy()
    d["sharpness"][sel] *= drop
    hit = np.zeros(len(vt), bool)
    hit[sel[d["sharpness"][sel] < config.blur_ratio * before]] = True  # a zero score (not measured) stays unruined
    return _finish(d, kind="blur", filter="blur", span=(t0, t0 + dur), ruined=_cells(d, vt, hit),
                   sigma=float(sigma) if d["frames"] else None, mean_drop=float(np.mean(drop)) if len(sel) else 1.0)


def inject_out_of_view(rec: HumanRecording, rng: np.random.Generator, t0: float, dur: float) -> HumanRecording:
    """The hands leave the camera's view in [t0, t0 + dur] (ground truth: every hidden frame's time)."""
    d = _copy(rec)
    vt = d["video_t"]
    hidden = (vt >= t0) & (vt <= t0 + dur)
    d["hands_visible"] = d["hands_visible"] & ~hidden
    return _finish(d, kind="out_of_view", filter="hands_visible", span=(t0, t0 + dur), ruined=_cells(d, vt, hidden))


def inject_dropout(rec: HumanRecording, rng: np.random.Generator, t0: float, dur: float,
                   sides: tuple[str, ...] = SIDES) -> HumanRecording:
    """Tracking lost for ``sides`` in [t0, t0 + dur] (the samples stay, flagged untracked)."""
    d = _copy(rec)
    pt = d["pose_t"]
    lost = (pt >= t0) & (pt <= t0 + dur)
    for s in sides:
        d["tracked"][s] = d["tracked"][s] & ~lost
    return _finish(d, kind="dropout", filter="untracked", span=(t0, t0 + dur), ruined=_cells(d, pt, lost),
                   sides=list(sides))


def inject_defects(rec: HumanRecording, rng: np.random.Generator, rates: DefectRates | dict = DefectRates(),
                   config: CurationConfig = CurationConfig()) -> HumanRecording:
    """A random mix by ``rates`` (a ``DefectRates`` or its fields as a dict): timestamp faults first (jitter,
    clock jumps, gaps), then walks, blur, hidden hands and tracking dropouts on the final clocks; events are placed
    uniformly and may overlap."""
    r = rates if isinstance(rates, DefectRates) else DefectRates.from_dict(rates)
    lo, hi = float(rec.video_t[0]), float(rec.video_t[-1])
    minutes = (hi - lo) / 60.0

    def events(rate: float):
        return range(rng.poisson(rate * minutes))

    def start(dur: float) -> float | None:
        return None if hi - lo - 1.0 - dur <= 0 else rng.uniform(lo + 0.5, hi - 0.5 - dur)

    out = inject_jitter(rec, rng, r.jitter_sigma_s, config) if r.jitter_sigma_s > 0 else HumanRecording(**_copy(rec))
    jumps = sorted(rng.uniform(lo + 0.5, hi - 1.0) for _ in events(r.clock_jumps_per_min))
    for at in jumps:  # in time order, so a jump never moves the hole an earlier one left
        out = inject_clock_jump(out, rng, str(rng.choice(["pose", "video"])), at, rng.uniform(*r.clock_jump_s), config)
    for _ in events(r.gaps_per_min):
        dur = rng.uniform(*r.gap_s)
        if (t0 := start(dur)) is not None:
            out = inject_stream_gap(out, rng, str(rng.choice(["pose", "video"])), t0, dur, config)
    for _ in events(r.walks_per_min):
        dist, speed = rng.uniform(*r.walk_m), rng.uniform(*r.walk_speed_mps)
        if (t0 := start(2 * dist / speed + 0.2)) is not None:
            out = inject_walking(out, rng, t0, dist, speed, bool(rng.random() < r.walk_hidden_p), config)
    for _ in events(r.blurs_per_min):
        dur = rng.uniform(*r.blur_s)
        if (t0 := start(dur)) is not None:
            out = inject_blur(out, rng, t0, dur, rng.uniform(*r.blur_sigma), r.blur_factor, config)
    for _ in events(r.out_of_view_per_min):
        dur = rng.uniform(*r.out_of_view_s)
        if (t0 := start(dur)) is not None:
            out = inject_out_of_view(out, rng, t0, dur)
    for _ in events(r.dropouts_per_min):
        dur = rng.uniform(*r.dropout_s)
        if (t0 := start(dur)) is not None:
            sides = SIDES if rng.random() < r.dropout_both_p else (str(rng.choice(SIDES)),)
            out = inject_dropout(out, rng, t0, dur, sides)
    return out
