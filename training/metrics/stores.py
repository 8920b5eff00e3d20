"""Reading action sequences from EpisodeStores and drawing the random training frames the metrics use."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.episodes import SOURCES, Episode, EpisodeStore


def open_episodes(root: str | Path, source: str | None = None, min_steps: int = 1) -> list[Episode]:
    """The committed episodes of the store at ``root`` (only those tagged ``source`` when given) with at least
    ``min_steps`` steps."""
    if source is not None and source not in SOURCES:
        raise ValueError(f"source: must be one of {SOURCES}, got {source!r}")
    store = EpisodeStore(root, create=False)
    eps = [ep for ep in store if (source is None or ep.source == source) and len(ep) >= min_steps]
    if not eps:
        what = f" with source {source!r}" if source else ""
        raise ValueError(f"{root}: no episodes{what} with at least {min_steps} steps")
    return eps


def sample_frames(sequences: list[np.ndarray], n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` actions drawn without replacement from all frames of ``sequences`` (all of them if fewer)."""
    pool = np.concatenate([np.asarray(s, np.float64) for s in sequences], axis=0)
    if n < 1:
        raise ValueError(f"n: must be >= 1, got {n}")
    if len(pool) <= n:
        return pool
    return pool[np.sort(rng.choice(len(pool), size=n, replace=False))]


def sample_episodes(episodes: list, n: int, rng: np.random.Generator) -> list:
    """``n`` episodes drawn without replacement, in store order."""
    if not 1 <= n <= len(episodes):
        raise ValueError(f"episodes: need 1..{len(episodes)}, got {n}")
    return [episodes[k] for k in sorted(rng.choice(len(episodes), size=n, replace=False))]
