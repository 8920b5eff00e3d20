"""Motion profiles v_t ∈ R^4 of an action sequence (Appendix A, "Action-Based Ego–Robot Episode and Frame
Pairing").

From each pair of consecutive actions A_{t-1}, A_t: the change of every command dimension; its root mean square
within each arm and hand group; each of the four channels smoothed by a nine-frame moving average, divided by its
temporal 90th percentile within the episode and capped at 3.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from shared import action_layout as al
from training.metrics.standardise import as_actions

SMOOTH_FRAMES = 9
PERCENTILE = 90.0
CAP = 3.0


def group_rms_change(actions) -> np.ndarray:
    """(T-1, 4): RMS of A_t − A_{t-1} within each group, in ``action_layout.GROUPS`` order; row k is frame k+1."""
    a = as_actions("actions", actions, al.ACTION_DIM)
    if a.shape[0] < 2:
        raise ValueError(f"actions: need at least 2 steps for a motion profile, got {a.shape[0]}")
    d = np.diff(a, axis=0)
    return np.stack([np.sqrt(np.mean(d[:, g.slice] ** 2, axis=1)) for g in al.GROUPS], axis=1)


def normalise_channels(x: np.ndarray, percentile: float = PERCENTILE, cap: float = CAP) -> np.ndarray:
    """Each column divided by its ``percentile``-th percentile and capped at ``cap``. A column whose percentile is
    0 maps its zeros to 0 and any motion above them to the cap (the ratio is unbounded)."""
    level = np.percentile(x, percentile, axis=0)
    safe = np.where(level > 0, level, 1.0)
    ratio = np.where(level > 0, x / safe, np.where(x > 0, cap, 0.0))
    return np.minimum(ratio, cap)


def motion_profile(actions, smooth: int = SMOOTH_FRAMES, percentile: float = PERCENTILE,
                   cap: float = CAP) -> np.ndarray:
    """The motion-profile vectors v_t (T-1, 4) of one episode's actions (T, 24); row k belongs to frame k+1.

    The moving average is centred over ``smooth`` frames, the sequence extended by its edge values."""
    if smooth < 1:
        raise ValueError(f"smooth: must be >= 1 frame, got {smooth}")
    rms = group_rms_change(actions)
    smoothed = uniform_filter1d(rms, size=smooth, axis=0, mode="nearest")
    return normalise_channels(smoothed, percentile, cap)


def progress(frames: np.ndarray, num_frames: int) -> np.ndarray:
    """Normalised progress u of frame indices in an episode of ``num_frames``: 0 at the first, 1 at the last."""
    if num_frames < 2:
        raise ValueError(f"num_frames: need at least 2, got {num_frames}")
    return np.asarray(frames, np.float64) / (num_frames - 1)
