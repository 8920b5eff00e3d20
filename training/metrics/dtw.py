"""Dynamic Time Warping over a local-cost matrix (Sakoe & Chiba), used by the episode and frame pairing.

The path runs from (0, 0) to (n-1, m-1) with steps (1, 1), (1, 0), (0, 1); a cell of cost +inf is forbidden
(the frame pairing's progress window). The accumulated cost is filled one anti-diagonal at a time (cells on
diagonal k depend only on diagonals k-1 and k-2), so the work is vectorised over each diagonal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DtwResult:
    """The optimal path (list of (i, j)), its total local cost, and the mean local cost along it."""

    path: list[tuple[int, int]]
    total: float
    mean: float


def accumulated_cost(cost: np.ndarray) -> np.ndarray:
    """P (n+1, m+1): P[i+1, j+1] is the least total cost of a path from (0, 0) to (i, j); row/column 0 pad."""
    c = np.asarray(cost, np.float64)
    if c.ndim != 2 or 0 in c.shape:
        raise ValueError(f"cost: expected a non-empty (n, m) matrix, got shape {c.shape}")
    if np.isnan(c).any() or (c < 0).any():
        raise ValueError("cost: local costs must be non-negative (+inf forbids a cell), got NaN or a negative")
    n, m = c.shape
    p = np.full((n + 1, m + 1), np.inf)
    p[0, 0] = 0.0
    for k in range(n + m - 1):
        i = np.arange(max(0, k - m + 1), min(n - 1, k) + 1)
        j = k - i
        best = np.minimum(np.minimum(p[i, j], p[i, j + 1]), p[i + 1, j])
        p[i + 1, j + 1] = c[i, j] + best
    return p


def dtw(cost) -> DtwResult:
    """The minimum-total-cost monotone path through ``cost`` (n, m) and its mean local cost.

    Ties while backtracking prefer the diagonal step, then the step in i. Raises ``ValueError`` when forbidden
    cells leave no path from (0, 0) to (n-1, m-1)."""
    c = np.asarray(cost, np.float64)
    p = accumulated_cost(c)
    n, m = c.shape
    total = p[n, m]
    if not np.isfinite(total):
        raise ValueError(f"cost: no monotone path from (0, 0) to ({n - 1}, {m - 1}) avoids the forbidden cells")
    i, j = n - 1, m - 1
    path = [(i, j)]
    while (i, j) != (0, 0):
        steps = [(i - 1, j - 1), (i - 1, j), (i, j - 1)]
        i, j = min((s for s in steps if s[0] >= 0 and s[1] >= 0), key=lambda s: p[s[0] + 1, s[1] + 1])
        path.append((i, j))
    path.reverse()
    return DtwResult(path, float(total), float(total / len(path)))


def euclidean_cost(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Pairwise Euclidean distances (n, m) between the rows of x (n, d) and y (m, d)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x, y: expected (n, d) and (m, d) arrays, got {x.shape} and {y.shape}")
    return np.linalg.norm(x[:, None, :] - y[None, :, :], axis=2)
