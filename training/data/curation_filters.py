"""The curation filters, one function each (paper Appendix "Dataset Curation and Diversity"); ``curation.py``
applies them in the paper's order. All functions are pure numpy on one stream's arrays.

Comparisons against a threshold allow ``EPS`` of float rounding, so a value exactly at a threshold counts as
reaching it (a 1.0 s / 1.0 m walk is locomotion; a 20 ms pose error is still valid, 21 ms is not).
"""

from __future__ import annotations

import cv2
import numpy as np

EPS = 1e-9


def timeline(video_t: np.ndarray, hz: float) -> np.ndarray:
    """The shared timeline: stamps every 1/hz s from the first video frame to the last (paper: 30 Hz)."""
    if len(video_t) == 0:
        return np.zeros(0)
    n = int(np.floor((video_t[-1] - video_t[0]) * hz + 1e-6)) + 1
    return video_t[0] + np.arange(n) / hz


def nearest(stream_t: np.ndarray, query_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour alignment: per query stamp, the index of the nearest stream sample (a tie goes to the
    earlier one) and the timestamp error |stream_t[idx] - query_t| [s]. An empty stream gives error inf."""
    q = np.asarray(query_t, np.float64)
    if len(stream_t) == 0:
        return np.zeros(len(q), np.int64), np.full(len(q), np.inf)
    j = np.clip(np.searchsorted(stream_t, q), 1, len(stream_t) - 1) if len(stream_t) > 1 else np.zeros(len(q), int)
    if len(stream_t) == 1:
        return j.astype(np.int64), np.abs(stream_t[0] - q)
    before, after = stream_t[j - 1], stream_t[j]
    idx = np.where(np.abs(after - q) < np.abs(q - before), j, j - 1).astype(np.int64)
    return idx, np.abs(stream_t[idx] - q)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The [start, stop) index ranges of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def visible_clips(video_t: np.ndarray, visible: np.ndarray, min_clip_s: float, min_ratio: float) -> np.ndarray:
    """Per video frame, whether it lies in a clip of at least ``min_clip_s`` with the hands visible in at least
    ``min_ratio`` of its frames (paper: 5 s, 90 %). Clips are non-overlapping and found greedily from the start:
    from a visible frame, the longest clip whose ratio holds, trimmed to end on a visible frame; a clip too short
    moves the start on to the next frame where a longer clip can begin."""
    vis = np.asarray(visible, bool)
    n = len(vis)
    keep = np.zeros(n, bool)
    s = np.concatenate([[0.0], np.cumsum(vis - min_ratio)])  # [a, b) holds the ratio iff s[b] >= s[a]
    neg_suffix_max = -np.maximum.accumulate(s[::-1])[::-1]  # non-decreasing
    i = 0
    while i < n:
        if not vis[i]:
            i += 1
            continue
        b = int(np.searchsorted(neg_suffix_max, -(s[i] - EPS), side="right")) - 1  # furthest b with s[b] >= s[i]
        while not vis[b - 1]:
            b -= 1
        if video_t[b - 1] - video_t[i] >= min_clip_s - EPS:
            keep[i:b] = True
            i = b
            continue
        # a later start reaches further only where s has dropped below s[i]
        lower = np.flatnonzero(s[i + 1:n] < s[i] - EPS)
        i = n if len(lower) == 0 else i + 1 + int(lower[0])
    return keep


def locomotion_intervals(video_t: np.ndarray, head_pos: np.ndarray, min_s: float, min_m: float, speed_mps: float,
                         merge_gap_s: float, vertical_axis: int = 2) -> list[tuple[float, float]]:
    """Locomotion intervals [t0, t1] of the head (the paper's fallback for body motion): maximal stretches of
    video-frame steps whose horizontal speed exceeds ``speed_mps`` (stretches at most ``merge_gap_s`` apart are
    one), kept when they last at least ``min_s`` and the head gets at least ``min_m`` away horizontally from where
    the stretch began (paper: 1.0 s, 1.0 m; an out-and-back walk counts by its farthest point)."""
    if len(video_t) < 2:
        return []
    xy = np.delete(np.asarray(head_pos, np.float64), vertical_axis, axis=1)
    moving = np.linalg.norm(np.diff(xy, axis=0), axis=1) > speed_mps * np.diff(video_t)
    stretches: list[list[int]] = []  # [first frame, last frame]
    for a, b in runs(moving):  # steps a..b-1 join frames a..b
        if stretches and video_t[a] - video_t[stretches[-1][1]] <= merge_gap_s + EPS:
            stretches[-1][1] = b
        else:
            stretches.append([a, b])
    out = []
    for a, b in stretches:
        far = float(np.max(np.linalg.norm(xy[a:b + 1] - xy[a], axis=1)))
        if video_t[b] - video_t[a] >= min_s - EPS and far >= min_m - EPS:
            out.append((float(video_t[a]), float(video_t[b])))
    return out


def within(t: np.ndarray, intervals, margin_s: float = 0.0) -> np.ndarray:
    """Per stamp, whether it lies in any closed interval [t0 - margin, t1 + margin]."""
    t = np.asarray(t, np.float64)
    out = np.zeros(len(t), bool)
    for t0, t1 in intervals:
        out |= (t >= t0 - margin_s - EPS) & (t <= t1 + margin_s + EPS)
    return out


def blurred(sharpness: np.ndarray, ratio: float, reference_quantile: float, min_sharpness: float) -> np.ndarray:
    """Per video frame, whether it is blurred: sharpness below ``ratio`` x the recording's ``reference_quantile``
    sharpness, or below the absolute ``min_sharpness`` (the paper names blur without a number: see the config)."""
    s = np.asarray(sharpness, np.float64)
    if len(s) == 0:
        return np.zeros(0, bool)
    return s < max(min_sharpness, ratio * float(np.quantile(s, reference_quantile)))


def untracked(tracked: dict[str, np.ndarray]) -> np.ndarray:
    """Per pose sample, whether a hand is not tracked (the paper's "malformed hand skeletons"): both hands of a
    bimanual sample must be tracked."""
    sides = list(tracked.values())
    return ~np.logical_and.reduce([np.asarray(v, bool) for v in sides])


def laplacian_sharpness(image: np.ndarray) -> float:
    """The sharpness score of one RGB uint8 frame: the variance of its Laplacian (grey levels)."""
    grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return float(cv2.Laplacian(grey, cv2.CV_64F).var())
