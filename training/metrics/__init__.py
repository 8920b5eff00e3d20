"""The paper's action-distribution alignment and action-based pairing metrics (Appendix A, eqs. (23)–(27)).

- ``normalise_actions`` / ``pooled_standardise``: Â = (A − μ) ⊘ σ with pooled statistics, eq. (23)
- ``iou_pca`` / ``pca_support``: support IoU on a shared 40 × 40 PCA grid, eq. (24)
- ``ovl`` / ``ovl_per_group``: KDE overlap of per-group magnitudes, eq. (25)
- ``motion_profile``: the four-channel motion profile v_t
- ``episode_pair_cost`` (eq. (26)) + ``hungarian_pairs``; ``frame_pair_cost`` (eq. (27)) + ``pair_frames``;
  ``median_then_mean``
- PSNR lives in ``training.metrics.image`` (it imports torch/kornia; this package does not).

CLI: ``python -m training.metrics compare STORE_A STORE_B --out DIR`` and ``... pair HUMAN ROBOT --out DIR``;
``python -m training.metrics.alignment_study`` makes fresh HT/G/R sets and measures them before and after the
conversion and style fixes (docs/action_alignment_study.md).
"""

from training.metrics.compare import Alignment, EpisodePairing, action_alignment, pair_episodes
from training.metrics.dtw import DtwResult, dtw, euclidean_cost
from training.metrics.kde import group_magnitudes, kde_density, ovl, ovl_per_group
from training.metrics.motion import motion_profile, progress
from training.metrics.pairing import (
    episode_cost_matrix, episode_pair_cost, frame_pair_cost, hungarian_pairs, median_then_mean, pair_frames,
)
from training.metrics.pca_support import fit_pca2, iou_pca, occupied_cells, pca_support
from training.metrics.standardise import PooledStats, normalise_actions, pooled_standardise, pooled_stats

__all__ = [
    "Alignment", "DtwResult", "EpisodePairing", "PooledStats", "action_alignment", "dtw", "episode_cost_matrix",
    "episode_pair_cost", "euclidean_cost", "fit_pca2", "frame_pair_cost", "group_magnitudes", "hungarian_pairs",
    "iou_pca", "kde_density", "median_then_mean", "motion_profile", "normalise_actions", "occupied_cells", "ovl",
    "ovl_per_group", "pair_episodes", "pair_frames", "pca_support", "pooled_standardise", "pooled_stats",
    "progress",
]
