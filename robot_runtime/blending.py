"""Streaming action-chunk blending (paper eq. (19), Appendix A)."""

from __future__ import annotations

import numpy as np


def overlap_steps(horizon: int, t: int, t_new: int) -> int:
    """N_ov = H + t - t': how many steps a chunk started at ``t`` (horizon H) overlaps one arriving at ``t'``.

    Zero when the old chunk is exhausted (t' >= t + H); requires t' >= t.
    """
    if t_new < t:
        raise ValueError(f"new chunk time t'={t_new} is before the active chunk time t={t}")
    return max(0, horizon + t - t_new)


def blend_chunks(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Paper eq. (19), Appendix A: A_exec[t'+r] = (1 - eta_r) A_old[t'+r] + eta_r A_new[t'+r],
    eta_r = (r + 1) / (N_ov + 1).

    ``old`` and ``new`` are the (N_ov, D) slices of the active and the new chunk over the overlap window, both
    starting at t' (r = 0 .. N_ov - 1). Returns the (N_ov, D) executed actions (float64). The weight on the new
    chunk grows linearly and never reaches 0 or 1 inside the window; after it the new chunk alone is executed.
    """
    old = np.asarray(old, np.float64)
    new = np.asarray(new, np.float64)
    if old.shape != new.shape or old.ndim != 2:
        raise ValueError(f"old and new overlap slices must both be (N_ov, D), got {old.shape} and {new.shape}")
    n_ov = old.shape[0]
    eta = (np.arange(n_ov, dtype=np.float64) + 1.0) / (n_ov + 1.0)
    return (1.0 - eta)[:, None] * old + eta[:, None] * new
