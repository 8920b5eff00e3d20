"""The two evaluations end to end: action-distribution alignment between two sources, and ego–robot episode and
frame pairing (Appendix A). Pure functions over arrays; the CLI adds the stores and the files."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared import action_layout as al
from training.metrics.kde import GRID_POINTS, GroupKde, mean_ovl, ovl_per_group
from training.metrics.motion import motion_profile
from training.metrics.pairing import (
    FRAME_STRIDE, LAMBDA_DUR, FramePairs, episode_cost_matrix, hungarian_pairs, pair_frames,
)
from training.metrics.pca_support import GRID_BINS, PcaSupport, pca_support
from training.metrics.standardise import PooledStats, pooled_standardise

SAMPLES = 10_000  # frames drawn from each source (the paper's figure)


@dataclass(frozen=True)
class Alignment:
    """IoU_PCA, OVL per group and their mean, with what the figures need."""

    stats: PooledStats
    support: PcaSupport
    groups: dict[str, GroupKde]
    n_a: int
    n_b: int

    @property
    def mean_ovl(self) -> float:
        return mean_ovl(self.groups)

    def to_json(self) -> dict:
        return {"iou_pca": self.support.iou, "ovl": {k: g.ovl for k, g in self.groups.items()},
                "mean_ovl": self.mean_ovl, "samples": {"a": self.n_a, "b": self.n_b},
                "grid_bins": int(self.support.cells_a.shape[0]),
                "occupied_cells": {"a": int(self.support.cells_a.sum()), "b": int(self.support.cells_b.sum())},
                "pca_explained": self.support.pca.explained.tolist(), "pooled": self.stats.to_json(),
                "action_names": list(al.NAMES)}


def action_alignment(actions_a: np.ndarray, actions_b: np.ndarray, bins: int = GRID_BINS,
                     n_grid: int = GRID_POINTS) -> Alignment:
    """Pooled standardisation (eq. (23)), IoU_PCA (eq. (24)) and per-group OVL (eq. (25)) of two action sets."""
    (std_a, std_b), stats = pooled_standardise(actions_a, actions_b)
    return Alignment(stats, pca_support(std_a, std_b, bins), ovl_per_group(std_a, std_b, n_grid),
                     len(std_a), len(std_b))


@dataclass(frozen=True)
class EpisodePairing:
    """Hungarian pairs (ego index, robot index) into the given lists, their C_pair, the frame pairs of each."""

    cost: np.ndarray
    pairs: list[tuple[int, int]]
    frames: list[FramePairs | None]  # None where the progress window left no DTW path
    reasons: list[str]

    def to_json(self) -> dict:
        return {"cost_matrix": self.cost.tolist(),
                "pairs": [{"ego": e, "robot": r, "c_pair": float(self.cost[e, r]),
                           "frames_ego": None if f is None else f.frames_ego,
                           "frames_robot": None if f is None else f.frames_robot,
                           "frame_mean_cost": None if f is None else f.mean_cost, "skipped": why or None}
                          for (e, r), f, why in zip(self.pairs, self.frames, self.reasons)]}


def pair_episodes(actions_ego: list[np.ndarray], actions_robot: list[np.ndarray], lambda_dur: float = LAMBDA_DUR,
                  stride: int = FRAME_STRIDE) -> EpisodePairing:
    """Motion profiles, C_pair (eq. (26)) for all pairs, Hungarian pairing, then frame DTW (eq. (27)) per pair."""
    prof_e = [motion_profile(a) for a in actions_ego]
    prof_r = [motion_profile(a) for a in actions_robot]
    cost = episode_cost_matrix(prof_e, prof_r, lambda_dur)
    pairs = hungarian_pairs(cost)
    frames, reasons = [], []
    for e, r in pairs:
        try:
            frames.append(pair_frames(prof_e[e], prof_r[r], stride))
            reasons.append("")
        except ValueError as err:
            frames.append(None)
            reasons.append(str(err))
    return EpisodePairing(cost, pairs, frames, reasons)
