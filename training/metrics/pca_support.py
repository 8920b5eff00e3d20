"""PCA-support IoU between two standardised action sets (paper eq. (24), Appendix A).

PCA is fitted jointly to both standardised sets; both are projected onto the same first two principal components;
the shared plane (the bounding box of all projected samples) is divided into a ``bins`` × ``bins`` grid and the
IoU of the two sets of occupied cells is the support overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from training.metrics.standardise import as_actions

GRID_BINS = 40  # the paper's 40 x 40 grid


@dataclass(frozen=True)
class Pca2:
    """The first two principal axes of a pooled set: ``project(x) = (x - mean) @ axes.T``."""

    mean: np.ndarray  # (D,)
    axes: np.ndarray  # (2, D), unit rows, decreasing variance
    explained: np.ndarray  # (2,) fraction of the pooled variance along each axis

    def project(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, np.float64) - self.mean) @ self.axes.T


def fit_pca2(*sources) -> Pca2:
    """PCA fitted jointly to the concatenation of ``sources`` (SVD of the centred pool)."""
    pool = np.concatenate([as_actions(f"sources[{k}]", s) for k, s in enumerate(sources)], axis=0)
    if pool.shape[1] < 2:
        raise ValueError(f"sources: need at least 2 coordinates for a 2-D PCA, got {pool.shape[1]}")
    mean = pool.mean(axis=0)
    _, s, vt = np.linalg.svd(pool - mean, full_matrices=False)
    var = s**2
    total = var.sum()
    explained = var[:2] / total if total > 0 else np.zeros(2)
    axes = vt[:2] * np.where(vt[:2].sum(axis=1, keepdims=True) < 0, -1.0, 1.0)  # deterministic sign
    return Pca2(mean, axes, explained)


def grid_edges(points: np.ndarray, bins: int = GRID_BINS) -> tuple[np.ndarray, np.ndarray]:
    """Edges (bins + 1 each) of a bins × bins grid spanning the bounding box of ``points`` (N, 2)."""
    if bins < 1:
        raise ValueError(f"bins: must be >= 1, got {bins}")
    lo, hi = points.min(axis=0), points.max(axis=0)
    hi = np.where(hi > lo, hi, lo + 1.0)  # a degenerate axis gets a unit-wide span
    return np.linspace(lo[0], hi[0], bins + 1), np.linspace(lo[1], hi[1], bins + 1)


def occupied_cells(points: np.ndarray, edges: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Boolean (bins_x, bins_y) grid: True where at least one of ``points`` (N, 2) falls. Points on the upper
    edge belong to the last cell; points outside the grid are ignored."""
    counts, _, _ = np.histogram2d(points[:, 0], points[:, 1], bins=edges)
    return counts > 0


def iou_pca(cells_ego: np.ndarray, cells_robot: np.ndarray) -> float:
    """IoU_PCA = |B_ego ∩ B_robot| / |B_ego ∪ B_robot| over occupied grid cells — paper eq. (24), Appendix A."""
    a, b = np.asarray(cells_ego, bool), np.asarray(cells_robot, bool)
    if a.shape != b.shape:
        raise ValueError(f"cells_robot: shape {b.shape} differs from cells_ego {a.shape}")
    union = np.logical_or(a, b).sum()
    if union == 0:
        raise ValueError("cells_ego, cells_robot: both empty, IoU undefined")
    return float(np.logical_and(a, b).sum() / union)


@dataclass(frozen=True)
class PcaSupport:
    """Everything Fig. (a) shows: the projections, the grid, the occupied cells and their IoU."""

    pca: Pca2
    proj_a: np.ndarray
    proj_b: np.ndarray
    edges: tuple[np.ndarray, np.ndarray]
    cells_a: np.ndarray
    cells_b: np.ndarray
    iou: float


def pca_support(std_a, std_b, bins: int = GRID_BINS) -> PcaSupport:
    """Joint PCA of two standardised sets, the shared grid, and IoU_PCA (paper eq. (24), Appendix A)."""
    pca = fit_pca2(std_a, std_b)
    pa, pb = pca.project(std_a), pca.project(std_b)
    edges = grid_edges(np.concatenate([pa, pb]), bins)
    ca, cb = occupied_cells(pa, edges), occupied_cells(pb, edges)
    return PcaSupport(pca, pa, pb, edges, ca, cb, iou_pca(ca, cb))
