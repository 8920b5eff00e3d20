"""Per-group magnitude densities and their overlap OVL (paper eq. (25), Appendix A).

Each arm or hand subvector of a standardised action is reduced to its Euclidean magnitude (how far that group's
command is from the pooled mean); the magnitude distribution of each source is estimated with a Gaussian KDE
(``scipy.stats.gaussian_kde``, Scott's bandwidth), evaluated on a grid shared by both sources and normalised to
sum to one; OVL is the sum of the lower envelope of the two densities.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import gaussian_kde

from shared import action_layout as al
from training.metrics.standardise import as_actions

GRID_POINTS = 512
GRID_PAD_BANDWIDTHS = 3.0  # the grid extends this many bandwidths beyond the pooled samples


def group_magnitudes(std_actions) -> dict[str, np.ndarray]:
    """‖Â_t[group]‖₂ per action-layout group (left_arm, left_hand, right_arm, right_hand), each (N,)."""
    a = as_actions("std_actions", std_actions, al.ACTION_DIM)
    return {g.name: np.linalg.norm(a[:, g.slice], axis=1) for g in al.GROUPS}


def kde_bandwidth(samples: np.ndarray) -> float:
    """The Gaussian kernel's standard deviation scipy uses for ``samples`` (0 for a degenerate set)."""
    x = np.asarray(samples, np.float64)
    if x.size < 2 or np.ptp(x) == 0:
        return 0.0
    return float(np.sqrt(gaussian_kde(x).covariance[0, 0]))


def kde_density(samples, grid: np.ndarray) -> np.ndarray:
    """The KDE of 1-D ``samples`` at the points of ``grid``, normalised to sum to one over the grid.

    A degenerate set (one sample, or all equal) is the KDE's zero-bandwidth limit: all mass in the grid point
    nearest the value."""
    x = np.asarray(samples, np.float64).reshape(-1)
    if x.size == 0 or not np.isfinite(x).all():
        raise ValueError(f"samples: need finite values, got {x.size} samples")
    grid = np.asarray(grid, np.float64)
    if kde_bandwidth(x) == 0.0:
        p = np.zeros_like(grid)
        p[int(np.argmin(np.abs(grid - x[0])))] = 1.0
        return p
    p = gaussian_kde(x)(grid)
    total = p.sum()
    if total <= 0:
        raise ValueError("grid: the density is zero everywhere on it (grid does not cover the samples)")
    return p / total


def ovl(p_ego, p_robot) -> float:
    """OVL = Σ_x min(p_ego(x), p_robot(x)) over a shared grid, each density summing to one — paper eq. (25),
    Appendix A. 1 for identical densities, 0 for disjoint ones."""
    p, q = np.asarray(p_ego, np.float64), np.asarray(p_robot, np.float64)
    if p.shape != q.shape:
        raise ValueError(f"p_robot: shape {q.shape} differs from p_ego {p.shape}")
    for name, d in (("p_ego", p), ("p_robot", q)):
        if (d < 0).any() or abs(d.sum() - 1.0) > 1e-6:
            raise ValueError(f"{name}: must be non-negative and sum to 1 (sum {d.sum():.6g})")
    return float(np.minimum(p, q).sum())


def shared_grid(a: np.ndarray, b: np.ndarray, n: int = GRID_POINTS) -> np.ndarray:
    """An evaluation grid covering both sample sets plus a margin of a few kernel bandwidths."""
    if n < 2:
        raise ValueError(f"n: need at least 2 grid points, got {n}")
    pad = GRID_PAD_BANDWIDTHS * max(kde_bandwidth(a), kde_bandwidth(b))
    lo, hi = min(a.min(), b.min()) - pad, max(a.max(), b.max()) + pad
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    return np.linspace(lo, hi, n)


@dataclass(frozen=True)
class GroupKde:
    """One group's grid, both densities, and their OVL."""

    grid: np.ndarray
    p_a: np.ndarray
    p_b: np.ndarray
    ovl: float


def ovl_per_group(std_a, std_b, n_grid: int = GRID_POINTS) -> dict[str, GroupKde]:
    """OVL of the magnitude densities of every action group between two standardised sets (paper eq. (25))."""
    ma, mb = group_magnitudes(std_a), group_magnitudes(std_b)
    out = {}
    for g in al.GROUPS:
        grid = shared_grid(ma[g.name], mb[g.name], n_grid)
        pa, pb = kde_density(ma[g.name], grid), kde_density(mb[g.name], grid)
        out[g.name] = GroupKde(grid, pa, pb, ovl(pa, pb))
    return out


def mean_ovl(groups: dict[str, GroupKde]) -> float:
    return float(np.mean([g.ovl for g in groups.values()]))
