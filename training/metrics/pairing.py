"""Action-based ego–robot episode and frame pairing (paper eqs. (26) and (27), Appendix A).

Episodes are paired one-to-one by the Hungarian assignment on C_pair (DTW of motion profiles plus a duration
penalty); within each pair, frames sampled every 15 frames are matched by a DTW whose local cost adds a progress
term and forbids matches more than 0.15 apart in progress. Scores over frame pairs are summarised as the
unweighted mean of the per-episode-pair medians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from training.metrics.dtw import dtw, euclidean_cost
from training.metrics.motion import progress

LAMBDA_DUR = 1.0  # the paper names λ_dur but gives no value; ours, set with --lambda-dur
FRAME_STRIDE = 15  # 30 Hz -> about 2 Hz
PROGRESS_WEIGHT = 0.2
PROGRESS_WINDOW = 0.15


def episode_pair_cost(v_ego: np.ndarray, v_robot: np.ndarray, frames_ego: int, frames_robot: int,
                      lambda_dur: float = LAMBDA_DUR) -> float:
    """C_pair = c̄_DTW + λ_dur |log(F_ego / F_robot)| — paper eq. (26), Appendix A.

    c̄_DTW is the mean Euclidean local cost along the optimal DTW path between the two motion-profile sequences
    (T, 4); F are the episode lengths in frames."""
    if frames_ego < 1 or frames_robot < 1:
        raise ValueError(f"frames_ego, frames_robot: must be >= 1, got {frames_ego}, {frames_robot}")
    if lambda_dur < 0:
        raise ValueError(f"lambda_dur: must be >= 0, got {lambda_dur}")
    mean_dtw = dtw(euclidean_cost(v_ego, v_robot)).mean
    return float(mean_dtw + lambda_dur * abs(np.log(frames_ego / frames_robot)))


def episode_cost_matrix(profiles_ego: Sequence[np.ndarray], profiles_robot: Sequence[np.ndarray],
                        lambda_dur: float = LAMBDA_DUR) -> np.ndarray:
    """C_pair (paper eq. (26)) for every ego × robot episode; a profile of T-1 rows is an episode of T frames."""
    return np.array([[episode_pair_cost(a, b, len(a) + 1, len(b) + 1, lambda_dur) for b in profiles_robot]
                     for a in profiles_ego])


def hungarian_pairs(cost: np.ndarray) -> list[tuple[int, int]]:
    """The minimum-total-cost one-to-one pairing of rows and columns (``scipy.optimize.linear_sum_assignment``)."""
    c = np.asarray(cost, np.float64)
    if c.ndim != 2 or 0 in c.shape or not np.isfinite(c).all():
        raise ValueError(f"cost: expected a finite non-empty (n, m) matrix, got shape {c.shape}")
    rows, cols = linear_sum_assignment(c)
    return [(int(r), int(k)) for r, k in zip(rows, cols)]


def frame_pair_cost(v_ego: np.ndarray, v_robot: np.ndarray, u_ego: np.ndarray, u_robot: np.ndarray,
                    weight: float = PROGRESS_WEIGHT, window: float = PROGRESS_WINDOW) -> np.ndarray:
    """c(i, j) = ‖v_i^ego − v_j^robot‖₂ + 0.2 |u_i^ego − u_j^robot|, +inf where |u_i − u_j| > 0.15 (no match
    allowed) — paper eq. (27), Appendix A."""
    du = np.abs(np.asarray(u_ego, np.float64)[:, None] - np.asarray(u_robot, np.float64)[None, :])
    if du.shape != (len(v_ego), len(v_robot)):
        raise ValueError(f"u_ego, u_robot: need one progress value per profile row, got {du.shape} for "
                         f"{(len(v_ego), len(v_robot))}")
    c = euclidean_cost(v_ego, v_robot) + weight * du
    return np.where(du <= window + 1e-12, c, np.inf)


@dataclass(frozen=True)
class FramePairs:
    """A monotone, possibly many-to-one correspondence of frame indices (into the episodes' frames)."""

    frames_ego: list[int]
    frames_robot: list[int]
    mean_cost: float


def sampled_frames(profile: np.ndarray, stride: int) -> np.ndarray:
    """Rows 0, stride, 2·stride, ... of a motion profile; row k belongs to frame k+1."""
    if stride < 1:
        raise ValueError(f"stride: must be >= 1, got {stride}")
    return np.arange(0, len(profile), stride)


def pair_frames(v_ego: np.ndarray, v_robot: np.ndarray, stride: int = FRAME_STRIDE,
                weight: float = PROGRESS_WEIGHT, window: float = PROGRESS_WINDOW) -> FramePairs:
    """Frame-level pairing of one episode pair: every ``stride``-th frame, DTW on c(i, j) (paper eq. (27))."""
    rows_e, rows_r = sampled_frames(v_ego, stride), sampled_frames(v_robot, stride)
    frames_e, frames_r = rows_e + 1, rows_r + 1
    u_e, u_r = progress(frames_e, len(v_ego) + 1), progress(frames_r, len(v_robot) + 1)
    res = dtw(frame_pair_cost(v_ego[rows_e], v_robot[rows_r], u_e, u_r, weight, window))
    return FramePairs([int(frames_e[i]) for i, _ in res.path], [int(frames_r[j]) for _, j in res.path], res.mean)


def median_then_mean(scores_per_pair: Sequence[Sequence[float]]) -> float:
    """The unweighted mean over episode pairs of each pair's median frame score (Appendix A)."""
    if len(scores_per_pair) == 0:
        raise ValueError("scores_per_pair: no episode pairs")
    medians = []
    for k, s in enumerate(scores_per_pair):
        s = np.asarray(s, np.float64)
        if s.size == 0:
            raise ValueError(f"scores_per_pair[{k}]: no frame scores")
        medians.append(np.median(s))
    return float(np.mean(medians))
