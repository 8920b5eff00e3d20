"""EpisodeCatalog: the episodes of several episode stores, known from their meta.json (source tag, length,
instruction, cameras) and grouped by source; steps are loaded on demand. Imports no training framework, so the
dataset tools (stats, export) start fast.

Training windows of an intervention-tagged episode (a DAgger recovery, meta ``intervention: true``) start only
from its first intervention tick (``EpisodeRef.first_step``): before the takeover the actions are the policy's
own, which went wrong, and are no labels to imitate (HG-DAgger; the paper's recovery data is the operator's).
``EpisodeCatalog(..., intervention_labels=False)`` trains on every step."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from shared.episodes import SOURCES, Episode, EpisodeFormatError, EpisodeStore


@dataclass(frozen=True)
class EpisodeRef:
    """One committed episode, known from its meta.json alone (steps are read when a window needs them)."""

    store: int  # position of its store in the catalog
    path: Path
    source: str
    num_steps: int
    instruction: str
    cameras: tuple[str, ...]
    meta: dict
    first_step: int = 0  # the first step a training window may start at (see the module doc)

    @property
    def train_steps(self) -> int:
        """How many window starts training may draw from this episode."""
        return max(0, self.num_steps - self.first_step)


def first_intervention_step(path: Path) -> int:
    """The first step whose ``intervention`` flag is set (the episode's length when none is)."""
    try:
        flags = pq.read_table(path / "steps.parquet", columns=["intervention"]).column("intervention")
    except (OSError, KeyError, pa.ArrowException) as e:
        raise EpisodeFormatError(f"{path}/steps.parquet: no readable intervention column ({e})") from None
    hits = np.flatnonzero(flags.to_numpy(zero_copy_only=False).astype(bool))
    return int(hits[0]) if len(hits) else len(flags)


class EpisodeCatalog:
    """The episodes of several stores, grouped by the source tag of their meta; loaded episodes are cached."""

    def __init__(self, stores: Sequence[EpisodeStore], intervention_labels: bool = True):
        if not stores:
            raise ValueError("stores: need at least one EpisodeStore")
        self.stores = list(stores)
        self.episodes: list[EpisodeRef] = []
        for k, store in enumerate(self.stores):
            for i in store.episode_indices():
                path = store.episodes_dir / f"episode_{i:06d}"
                try:
                    meta = json.loads((path / "meta.json").read_text())
                except (OSError, ValueError) as e:
                    raise EpisodeFormatError(f"{path}/meta.json: unreadable ({e})") from None
                if meta.get("source") not in SOURCES:
                    raise EpisodeFormatError(f"{path}/meta.json: source: expected one of {SOURCES}, "
                                             f"got {meta.get('source')!r}")
                n = int(meta.get("num_steps", 0))
                first = first_intervention_step(path) if intervention_labels and meta.get("intervention") and n else 0
                self.episodes.append(EpisodeRef(k, path, meta["source"], n, str(meta.get("instruction", "")),
                                                tuple(meta.get("cameras", ())), meta, min(first, n)))
        self._cache: dict[int, Episode] = {}

    @classmethod
    def open(cls, roots: Sequence[str | Path], intervention_labels: bool = True) -> "EpisodeCatalog":
        """Open existing stores (never creates one: a wrong path is an error naming it)."""
        return cls([EpisodeStore(r, create=False) for r in roots], intervention_labels)

    def __len__(self) -> int:
        return len(self.episodes)

    def drop(self, predicate) -> int:
        """Remove the episodes whose ``EpisodeRef`` matches ``predicate`` (before any is loaded); how many went."""
        if self._cache:
            raise RuntimeError("drop: episodes were already loaded by position; drop before loading")
        before = len(self.episodes)
        self.episodes = [r for r in self.episodes if not predicate(r)]
        return before - len(self.episodes)

    def by_source(self) -> dict[str, list[int]]:
        """Source -> positions (into ``episodes``) of its episodes with steps to train on."""
        out: dict[str, list[int]] = {}
        for e, ref in enumerate(self.episodes):
            if ref.train_steps > 0:
                out.setdefault(ref.source, []).append(e)
        return out

    def frames_per_source(self) -> dict[str, int]:
        """Source -> frames training draws windows from (intervention-tagged episodes: from their takeover on)."""
        return {s: sum(self.episodes[e].train_steps for e in es) for s, es in self.by_source().items()}

    def episode(self, e: int) -> Episode:
        if e not in self._cache:
            self._cache[e] = Episode(self.episodes[e].path)
        return self._cache[e]

    def release(self, e: int) -> None:
        """Drop episode ``e`` from the cache (a pass that streams through every episode keeps memory flat)."""
        self._cache.pop(e, None)
