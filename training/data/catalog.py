"""EpisodeCatalog: the episodes of several episode stores, known from their meta.json (source tag, length,
instruction, cameras) and grouped by source; steps are loaded on demand. Imports no training framework, so the
dataset tools (stats, export) start fast."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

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


class EpisodeCatalog:
    """The episodes of several stores, grouped by the source tag of their meta; loaded episodes are cached."""

    def __init__(self, stores: Sequence[EpisodeStore]):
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
                self.episodes.append(EpisodeRef(k, path, meta["source"], int(meta.get("num_steps", 0)),
                                                str(meta.get("instruction", "")), tuple(meta.get("cameras", ())), meta))
        self._cache: dict[int, Episode] = {}

    @classmethod
    def open(cls, roots: Sequence[str | Path]) -> "EpisodeCatalog":
        """Open existing stores (never creates one: a wrong path is an error naming it)."""
        return cls([EpisodeStore(r, create=False) for r in roots])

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
        """Source -> positions (into ``episodes``) of its non-empty episodes."""
        out: dict[str, list[int]] = {}
        for e, ref in enumerate(self.episodes):
            if ref.num_steps > 0:
                out.setdefault(ref.source, []).append(e)
        return out

    def frames_per_source(self) -> dict[str, int]:
        return {s: sum(self.episodes[e].num_steps for e in es) for s, es in self.by_source().items()}

    def episode(self, e: int) -> Episode:
        if e not in self._cache:
            self._cache[e] = Episode(self.episodes[e].path)
        return self._cache[e]

    def release(self, e: int) -> None:
        """Drop episode ``e`` from the cache (a pass that streams through every episode keeps memory flat)."""
        self._cache.pop(e, None)
