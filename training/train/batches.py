"""Global batches with a fixed per-source composition (paper Appendix: "Each Stage 2 batch maintains an
approximately 1:1:1 ratio of task-specific ego, glove, and robot demonstrations").

Each batch holds ``per_source_counts(weights, B, step)`` windows of each source (largest remainder, the extra
windows rotating between sources with equal remainders, so over steps the ratio is exact); inside a source every
frame is equally likely. Batch ``k`` is drawn from ``PCG64([seed, k])`` alone, so it does not depend on the batches
before it: a resumed run draws the same next batch, and DDP process ``r`` of ``w`` takes its contiguous share
(``rank_slice``) of the same global batch a single process would train on.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from training.data.catalog import EpisodeCatalog
from training.data.loader import trainable_spans, uniform_frames
from training.data.mixes import check_weights


def per_source_counts(weights: Mapping[str, float], batch_size: int, step: int = 0) -> dict[str, int]:
    """Windows per source in one batch of ``batch_size``: floor(w * B) each, the remaining ones to the largest
    fractional parts (ties: rotating with ``step``). Sums to ``batch_size``; sources in sorted order."""
    w = check_weights(weights)
    names = sorted(w)
    exact = np.array([w[s] * batch_size for s in names])
    counts = np.floor(exact + 1e-9).astype(int)
    left = batch_size - int(counts.sum())
    frac = exact - counts
    n = len(names)
    order = sorted(range(n), key=lambda i: (-round(frac[i], 9), (i - step) % n))
    for i in order[:left]:
        counts[i] += 1
    return {s: int(c) for s, c in zip(names, counts)}


class StratifiedBatches:
    """Batch k -> arrays (episode position, step) of ``batch_size`` windows with the composition above."""

    def __init__(self, catalog: EpisodeCatalog, weights: Mapping[str, float], batch_size: int, seed: int = 0):
        self.weights, self.batch_size, self.seed = check_weights(weights), int(batch_size), int(seed)
        groups = catalog.by_source()
        missing = [s for s in self.weights if s not in groups]
        if missing:
            have = {s: len(v) for s, v in groups.items()}
            raise ValueError(f"mix: source(s) {missing} have a positive weight but no episodes in the data "
                             f"(episodes per source: {have})")
        self._eps = {s: np.array(groups[s]) for s in self.weights}
        self._span = {s: trainable_spans(catalog, groups[s]) for s in self.weights}

    def batch(self, k: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """(episode positions, steps, source per row) of global batch ``k``."""
        rng = np.random.Generator(np.random.PCG64([self.seed, int(k)]))
        eps, steps, srcs = [], [], []
        for s, n in per_source_counts(self.weights, self.batch_size, k).items():
            e, t = uniform_frames(rng, self._eps[s], self._span[s][0], n, self._span[s][1])
            eps.append(e)
            steps.append(t)
            srcs += [s] * n
        perm = rng.permutation(self.batch_size)
        return np.concatenate(eps)[perm], np.concatenate(steps)[perm], [srcs[i] for i in perm]


def rank_slice(batch_size: int, rank: int, world: int) -> slice:
    """The rows of a global batch that DDP process ``rank`` of ``world`` trains on (contiguous, equal sizes)."""
    if batch_size % world:
        raise ValueError(f"batch_size {batch_size} must be divisible by the number of processes {world}")
    per = batch_size // world
    return slice(rank * per, (rank + 1) * per)


class BatchIndexSampler(torch.utils.data.Sampler):
    """DataLoader ``batch_sampler``: yields this process's rows of batches ``start, start+1, ...`` as lists of
    (episode position, step) pairs."""

    def __init__(self, batches: StratifiedBatches, start: int, stop: int, rank: int = 0, world: int = 1):
        self.batches, self.start, self.stop = batches, int(start), int(stop)
        self.rows = rank_slice(batches.batch_size, rank, world)

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def __iter__(self):
        for k in range(self.start, self.stop):
            eps, steps, _ = self.batches.batch(k)
            yield list(zip(eps[self.rows].tolist(), steps[self.rows].tolist()))
