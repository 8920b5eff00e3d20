"""Pooled standardisation of action arrays (paper eq. (23), Appendix A).

Before two action distributions are compared, every coordinate of A_t is standardised with the mean and standard
deviation pooled over all the sources compared, so both sources sit in one shared coordinate frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.action_layout import normalize_actions


def as_actions(name: str, a, dim: int | None = None) -> np.ndarray:
    """``a`` as a finite float64 (N, D) array; bad input raises ``ValueError`` naming ``name``."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected an (N, D) array of actions, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name}: no samples")
    if dim is not None and arr.shape[1] != dim:
        raise ValueError(f"{name}: expected {dim} coordinates per action, got {arr.shape[1]}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or Inf")
    return arr


@dataclass(frozen=True)
class PooledStats:
    """Per-coordinate pooled mean ``mu`` and standard deviation ``sigma`` (population, ddof=0)."""

    mu: np.ndarray
    sigma: np.ndarray

    def to_json(self) -> dict:
        return {"mu": self.mu.tolist(), "sigma": self.sigma.tolist()}


def pooled_stats(*sources) -> PooledStats:
    """Mean and standard deviation of each coordinate over the samples of all ``sources`` together.

    A coordinate that is constant over the pool (e.g. a hand that never moves in any source) has sigma 0; it is
    given sigma 1 so it standardises to 0 instead of dividing by zero."""
    if not sources:
        raise ValueError("sources: need at least one array of actions")
    first = as_actions("sources[0]", sources[0])
    arrays = [first] + [as_actions(f"sources[{k}]", s, first.shape[1]) for k, s in enumerate(sources[1:], 1)]
    pool = np.concatenate(arrays, axis=0)
    mu = pool.mean(axis=0)
    sigma = pool.std(axis=0)
    sigma = np.where(sigma > 0, sigma, 1.0)
    return PooledStats(mu, sigma)


def normalise_actions(actions, stats: PooledStats) -> np.ndarray:
    """Â_t = (A_t − μ) ⊘ σ: element-wise standardisation with pooled statistics — paper eq. (23), Appendix A."""
    a = as_actions("actions", actions, stats.mu.shape[0])
    return normalize_actions(a, stats.mu, stats.sigma)


def pooled_standardise(*sources) -> tuple[list[np.ndarray], PooledStats]:
    """Every source standardised with the statistics pooled over all of them (paper eq. (23), Appendix A)."""
    stats = pooled_stats(*sources)
    return [normalise_actions(s, stats) for s in sources], stats
