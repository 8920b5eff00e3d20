"""Action normalisation (paper eq. (23), Appendix A) and its statistics for the joint state q and the actions
(stored in the model as buffers, so in every checkpoint). The model sees (x - mean) / std and returns actions in
robot units. The equation itself is ``shared.action_layout.normalize_actions`` (re-exported here)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.action_layout import ACTION_DIM, LOWER, UPPER, denormalize_actions, normalize_actions

__all__ = ["NormStats", "denormalize_actions", "normalize_actions"]

MIN_STD = 1e-2  # a channel that never moves in the data is not blown up by 1/std


@dataclass(frozen=True)
class NormStats:
    q_mean: np.ndarray
    q_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray

    def __post_init__(self):
        for name in ("q_mean", "q_std", "action_mean", "action_std"):
            a = np.asarray(getattr(self, name), np.float32)
            if a.shape != (ACTION_DIM,) or not np.isfinite(a).all():
                raise ValueError(f"NormStats.{name} must be {ACTION_DIM} finite floats, got shape {a.shape}")
            if name.endswith("std") and (a <= 0).any():
                raise ValueError(f"NormStats.{name} must be positive")
            object.__setattr__(self, name, a)

    @classmethod
    def from_limits(cls) -> "NormStats":
        """Data-free default: the middle of the joint limits, a quarter of the range as scale."""
        mean = ((LOWER + UPPER) / 2).astype(np.float32)
        std = np.maximum((UPPER - LOWER) / 4, MIN_STD).astype(np.float32)
        return cls(mean, std, mean.copy(), std.copy())

    @classmethod
    def from_data(cls, q: np.ndarray, actions: np.ndarray) -> "NormStats":
        """Per-channel mean/std over all samples: ``q`` (N, 24), ``actions`` (..., 24)."""
        q = np.asarray(q, np.float64).reshape(-1, ACTION_DIM)
        a = np.asarray(actions, np.float64).reshape(-1, ACTION_DIM)
        if len(q) == 0 or len(a) == 0:
            raise ValueError("NormStats.from_data needs at least one sample")
        return cls(q.mean(0), np.maximum(q.std(0), MIN_STD), a.mean(0), np.maximum(a.std(0), MIN_STD))

    def as_dict(self) -> dict[str, list[float]]:
        return {k: getattr(self, k).tolist() for k in ("q_mean", "q_std", "action_mean", "action_std")}
