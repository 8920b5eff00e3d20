"""Training windows from several episode stores, sampled per source (HB, HT, G, R) with configurable weights.

A window is what one training example needs (paper Sec. III-C, eq. (6)): the observation images o_t per camera, the
joint state q_t, the action chunk A_t..A_{t+H-1} (H = 50, 24 channels; past the episode's end the last action is
repeated and ``action_is_pad`` marks those rows, as pi0 / LeRobot do) and the instruction l.

    catalog = EpisodeCatalog.open(["data/ht", "data/glove", "data/robot"])   # training.data.catalog
    sampler = MixSampler(catalog, get_mix("stage2_open_box"), seed=0)
    stats = mix_norm_stats(catalog, sampler.weights, seed=0)          # paper eq. (23), Appendix A
    loader = DataLoader(MixedWindows(catalog, sampler.weights, seed=0), batch_size=32)
    # sources with other cameras fill the policy's slots: the ego view of HT as "top", blank wrists + image_mask
    slots = {"top": ("top", "ego"), "wrist_left": ("wrist_left",), "wrist_right": ("wrist_right",)}
    MixedWindows(catalog, sampler.weights, seed=0, cameras=slots, blank_missing=True)

Drawing is two-stage: a source by its weight, then a frame uniformly among that source's frames (so every window
start of a source is equally likely). Everything is drawn from ``numpy.random.Generator(PCG64(seed))``; the same
seed gives the same windows (per DataLoader worker, the worker id is mixed into the seed).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from shared.action_layout import ACTION_DIM, HORIZON
from training.data.catalog import EpisodeCatalog
from training.data.mixes import check_weights
from training.policy.stats import NormStats


def uniform_frames(rng: np.random.Generator, episodes: np.ndarray, cum_steps: np.ndarray,
                   n: int, first: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` (episode, step) pairs drawn uniformly over every frame of ``episodes`` (``cum_steps``: the cumulative
    counts of their trainable steps), so a long episode gives proportionally more windows; ``first``: each
    episode's first trainable step (``EpisodeRef.first_step``), added to the drawn step."""
    flat = rng.integers(0, cum_steps[-1], size=n)
    j = np.searchsorted(cum_steps, flat, side="right")
    t = flat - np.concatenate([[0], cum_steps[:-1]])[j]
    return episodes[j], t if first is None else t + first[j]


def trainable_spans(catalog: EpisodeCatalog, positions: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative trainable step counts, first trainable steps) of the episodes at ``positions``, as
    ``uniform_frames`` takes them."""
    refs = [catalog.episodes[e] for e in positions]
    return np.cumsum([r.train_steps for r in refs]), np.array([r.first_step for r in refs], np.int64)


class MixSampler:
    """Draws window starts (episode position, step) by per-source weights; seeded and reproducible."""

    def __init__(self, catalog: EpisodeCatalog, weights: Mapping[str, float], seed: int = 0):
        self.catalog = catalog
        self.weights = check_weights(weights)
        groups = catalog.by_source()
        missing = [s for s in self.weights if s not in groups]
        if missing:
            have = {s: len(v) for s, v in groups.items()}
            raise ValueError(f"weights: source(s) {missing} have a positive weight but no episodes "
                             f"in these stores (episodes per source: {have})")
        self.sources = sorted(self.weights)
        self._p = np.array([self.weights[s] for s in self.sources])
        self._eps = {s: np.array(groups[s]) for s in self.sources}
        self._span = {s: trainable_spans(catalog, groups[s]) for s in self.sources}
        self.rng = np.random.Generator(np.random.PCG64(seed))

    def draw(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``n`` windows: (source index into ``self.sources``, episode position, step), each (n,)."""
        src = self.rng.choice(len(self.sources), size=n, p=self._p)
        ep, step = np.empty(n, np.int64), np.empty(n, np.int64)
        for k, s in enumerate(self.sources):
            sel = np.flatnonzero(src == k)
            ep[sel], step[sel] = uniform_frames(self.rng, self._eps[s], self._span[s][0], len(sel), self._span[s][1])
        return src, ep, step


def action_chunk(actions: np.ndarray, t: int, horizon: int = HORIZON) -> tuple[np.ndarray, np.ndarray]:
    """A_t..A_{t+H-1} of one episode (T, 24) -> chunk (H, 24) float32 and is_pad (H,) bool (rows past the end
    repeat the last action)."""
    n = len(actions)
    if not 0 <= t < n:
        raise IndexError(f"step {t} out of range [0, {n})")
    idx = np.arange(t, t + horizon)
    return actions[np.minimum(idx, n - 1)].astype(np.float32), idx >= n


Cameras = Sequence[str] | Mapping[str, Sequence[str]] | None


def _camera_slots(cameras: Cameras, recorded: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """Slot -> candidate recorded cameras (first recorded one wins): None = every recorded camera as itself; a
    list of names = those; a mapping e.g. {"top": ("top", "ego"), "wrist_left": ("wrist_left",)} lets sources
    with other cameras (the ego view of HB / HT) fill the policy's slots."""
    if cameras is None:
        return {c: (c,) for c in recorded}
    if isinstance(cameras, Mapping):
        return {slot: (c,) if isinstance(c, str) else tuple(c) for slot, c in cameras.items()}
    return {c: (c,) for c in cameras}


def load_window(catalog: EpisodeCatalog, e: int, t: int, cameras: Cameras = None, horizon: int = HORIZON,
                blank_missing: bool = False) -> dict:
    """One training example: images {slot: uint8 (H, W, 3) tensor}, image_mask {slot: bool} (False = no camera
    of that slot recorded, image blank; only with ``blank_missing``, else a KeyError naming it), q (24,), actions
    (horizon, 24), action_is_pad (horizon,), instruction, source, episode (its path), step."""
    ep = catalog.episode(e)
    slots = _camera_slots(cameras, ep.cameras)
    found = {slot: next((c for c in cands if c in ep.cameras), None) for slot, cands in slots.items()}
    missing = [slot for slot, c in found.items() if c is None]
    if missing and not blank_missing:
        raise KeyError(f"cameras: {missing} not recorded in {ep.path} (it has {list(ep.cameras)})")
    images = {slot: torch.from_numpy(ep.frame(c, t)) for slot, c in found.items() if c is not None}
    if missing:
        if not images:
            raise KeyError(f"cameras: none of {list(slots)} recorded in {ep.path} (it has {list(ep.cameras)})")
        shape = next(iter(images.values())).shape
        images |= {slot: torch.zeros(shape, dtype=torch.uint8) for slot in missing}
    chunk, pad = action_chunk(ep.action, t, horizon)
    return {"images": {slot: images[slot] for slot in slots},
            "image_mask": {slot: c is not None for slot, c in found.items()}, "q": torch.from_numpy(ep.q[t].copy()), "actions": torch.from_numpy(chunk),
            "action_is_pad": torch.from_numpy(pad), "instruction": ep.instruction[t],
            "source": ep.source, "episode": str(ep.path), "step": int(t)}


class WindowDataset(Dataset):
    """Map-style: every step of every episode is one window (for evaluation passes and the exporter's checks)."""

    def __init__(self, catalog: EpisodeCatalog, cameras: Cameras = None, horizon: int = HORIZON,
                 blank_missing: bool = False):
        self.catalog, self.cameras, self.horizon, self.blank_missing = catalog, cameras, horizon, blank_missing
        self._cum = np.cumsum([r.num_steps for r in catalog.episodes])

    def __len__(self) -> int:
        return int(self._cum[-1]) if len(self._cum) else 0

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self):
            raise IndexError(f"window {i} out of range [0, {len(self)})")
        e = int(np.searchsorted(self._cum, i, side="right"))
        return load_window(self.catalog, e, i - (int(self._cum[e - 1]) if e else 0), self.cameras, self.horizon,
                           self.blank_missing)


class MixedWindows(IterableDataset):
    """Endless (or ``num_samples`` long) stream of windows drawn by the per-source weights."""

    def __init__(self, catalog: EpisodeCatalog, weights: Mapping[str, float], seed: int = 0,
                 cameras: Cameras = None, num_samples: int | None = None, horizon: int = HORIZON,
                 blank_missing: bool = False):
        MixSampler(catalog, weights, seed)  # validates weights against the stores now, not in a worker
        if num_samples is not None and num_samples < 0:
            raise ValueError(f"num_samples: must be >= 0, got {num_samples}")
        self.catalog, self.weights, self.seed = catalog, check_weights(weights), int(seed)
        self.cameras, self.num_samples, self.horizon, self.blank_missing = cameras, num_samples, horizon, blank_missing

    def __iter__(self):
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        sampler = MixSampler(self.catalog, self.weights, seed=self.seed * 1000 + wid)
        left = None if self.num_samples is None else len(range(wid, self.num_samples, nw))
        while left is None or left > 0:
            n = 256 if left is None else min(256, left)
            _, eps, steps = sampler.draw(n)
            for e, t in zip(eps, steps):
                yield load_window(self.catalog, int(e), int(t), self.cameras, self.horizon, self.blank_missing)
            if left is not None:
                left -= n


def mix_norm_stats(catalog: EpisodeCatalog, weights: Mapping[str, float] | None = None, seed: int = 0,
                   num_samples: int = 200_000) -> NormStats:
    """Normalisation statistics (mu, sigma of paper eq. (23), Appendix A) for q and the actions over the mix a
    training run samples: ``num_samples`` frames drawn by ``weights`` (``NormStats.from_data`` on them). Without
    weights: every trainable frame of every episode once (the pooled data)."""
    if weights is None:
        spans = [(catalog.episode(e), r.first_step) for e, r in enumerate(catalog.episodes) if r.train_steps]
        if not spans:
            raise ValueError("catalog: no non-empty episodes to compute statistics from")
        return NormStats.from_data(np.concatenate([ep.q[f:] for ep, f in spans]),
                                   np.concatenate([ep.action[f:] for ep, f in spans]))
    if num_samples < 1:
        raise ValueError(f"num_samples: must be >= 1, got {num_samples}")
    _, eps, steps = MixSampler(catalog, weights, seed).draw(num_samples)
    q, a = np.empty((num_samples, ACTION_DIM), np.float32), np.empty((num_samples, ACTION_DIM), np.float32)
    for e in np.unique(eps):
        sel = np.flatnonzero(eps == e)
        ep = catalog.episode(int(e))
        q[sel], a[sel] = ep.q[steps[sel]], ep.action[steps[sel]]
    return NormStats.from_data(q, a)
