"""Episode stores with synthetic frames and known values, for the dataset-tool tests (loader, export, stats)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.action_layout import ACTION_DIM
from shared.episodes import EpisodeStore

CAMERAS = ("top", "wrist_left")


def frame(source_k: int, episode: int, t: int, hw=(48, 64)) -> np.ndarray:
    """A smooth, recognisable frame: a horizontal gradient, a vertical gradient, a per-episode level; a bright
    square moves with t (so frames of one episode differ)."""
    h, w = hw
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    img[..., 1] = np.linspace(0, 255, h, dtype=np.uint8)[:, None]
    img[..., 2] = (40 * source_k + 25 * episode) % 256
    x = (4 * t) % (w - 8)
    img[8:16, x:x + 8] = 255
    return img


def action_value(source_k: int, episode: int, t: int) -> np.ndarray:
    """Channel c of step t: distinct per source, episode and step."""
    return (source_k * 10.0 + episode + 0.01 * t + 0.001 * np.arange(ACTION_DIM)).astype(np.float32)


def write_store(root: Path, source: str, lengths: list[int], *, source_k: int = 0, cameras=CAMERAS,
                hw=(48, 64), meta_extra: dict | None = None, instructions: list[str] | None = None) -> EpisodeStore:
    """One store of ``source`` episodes with the given lengths; q = action - 0.5, actions from ``action_value``."""
    store = EpisodeStore(root)
    for e, n in enumerate(lengths):
        instr = instructions[e] if instructions else f"{source} task {e % 2}"
        extra = dict(meta_extra or {})
        with store.begin_episode(source=source, instruction=instr, task="pick_place", seed=e, **extra) as w:
            for t in range(n):
                a = action_value(source_k, e, t)
                w.add_step(q=a - 0.5, action=a, images={c: frame(source_k, e, t, hw) for c in cameras},
                           stamp_ns=int(t * 1e9 / 30))
    return store
