"""Sharded, seeded, resumable generation into one episode store.

Jobs 0..N-1 of a (source, task) are dealt round-robin: shard I of K takes the indices i with i % K == I. Shards
run as independent processes (here: ``run_local`` with one process per core; across machines: ``run_ray``, one Ray
task per shard, every worker writing into the same store on a shared filesystem). They never collide on episode
indices: ``EpisodeWriter`` publishes an episode by an atomic ``rename`` of its partial folder onto the next free
``episode_NNNNNN``, which fails if another writer took that name first, and then tries the next one.

A job is complete when all its segments are in the store (``meta["job"]``, ``segment``, ``segments_total``); a
killed shard leaves its committed episodes intact and, at most, its one unfinished episode as a ``.partial-*``
folder; running the shard again skips what is complete and redoes the rest (the same seeds: the same episodes).
A job that made no episode at all (curation kept nothing) leaves a marker in ``<store>/generation/empty/`` instead.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from shared.episodes import EpisodeStore
from shared.episodes.format import EPISODE_DIR, write_json_durable
from training.data.generate.sources import GenConfig, check_job, run_job

EMPTY_DIR = "generation/empty"  # <store>/generation/empty/<source>_<task>_<index>.json: jobs that made no episode


@dataclass(frozen=True)
class Shard:
    index: int
    count: int

    @classmethod
    def parse(cls, text: str) -> "Shard":
        try:
            i, k = (int(v) for v in str(text).split("/"))
        except ValueError:
            raise ValueError(f"shard: expected I/K (e.g. 0/4), got {text!r}") from None
        if not (k >= 1 and 0 <= i < k):
            raise ValueError(f"shard: need K >= 1 and 0 <= I < K, got {text!r}")
        return cls(i, k)

    def indices(self, n: int) -> list[int]:
        return list(range(self.index, int(n), self.count))


def done_jobs(store: EpisodeStore) -> dict[tuple[str, str, int], tuple[set[int], int]]:
    """(source, task, index) -> (segments present, segments the job has) over the store's committed episodes."""
    out: dict = defaultdict(lambda: (set(), 0))
    for p in store.episodes_dir.iterdir():
        if not EPISODE_DIR.match(p.name):
            continue
        try:
            meta = json.loads((p / "meta.json").read_text())
        except (OSError, ValueError):
            continue
        job = meta.get("job")
        if not job:
            continue
        key = (job["source"], job["task"], int(job["index"]))
        segs, _ = out[key]
        segs.add(int(meta.get("segment", 0)))
        out[key] = (segs, int(meta.get("segments_total", 1)))
    return dict(out)


def _empty_marker(store: EpisodeStore, source: str, task: str, index: int) -> Path:
    return store.root / EMPTY_DIR / f"{source}_{task}_{int(index):06d}.json"


def mark_empty(store: EpisodeStore, source: str, task: str, index: int, why: dict) -> None:
    """Record a job that made no episode (curation kept nothing), so a resumed run does not redo it."""
    path = _empty_marker(store, source, task, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_durable(path, {"source": source, "task": task, "index": int(index), **why})


def pending(store: EpisodeStore, source: str, task: str, indices) -> list[tuple[int, set[int]]]:
    """The jobs among ``indices`` not complete in the store, with the segments each already has."""
    done = done_jobs(store)
    for i in indices:
        if _empty_marker(store, source, task, i).is_file():
            done[(source, task, int(i))] = ({-1}, 1)  # complete: nothing to make
    out = []
    for i in indices:
        segs, total = done.get((source, task, int(i)), (set(), 0))
        if not total or len(segs) < total:
            out.append((int(i), segs))
    return out


def run_shard(root: str | Path, source: str, task: str, episodes: int, shard: Shard = Shard(0, 1),
              cfg: GenConfig = GenConfig(), progress: bool = True) -> dict:
    """Generate this shard's pending jobs; returns a summary (jobs run, episodes written, skipped)."""
    check_job(source, task)
    store = EpisodeStore(root)
    mine = shard.indices(episodes)
    todo = pending(store, source, task, mine)
    written = 0
    bar = tqdm(todo, desc=f"{source} {task} {shard.index}/{shard.count}", unit="job", disable=not progress,
               file=sys.stderr, position=shard.index, leave=True)
    for i, segs in bar:
        paths = run_job(store, source, task, i, cfg, skip_segments=frozenset(segs))
        if not paths and not segs:
            mark_empty(store, source, task, i, {"reason": "curation kept no segment"})
        written += len(paths)
        bar.set_postfix(episodes=written)
    bar.close()
    return {"shard": f"{shard.index}/{shard.count}", "jobs": len(todo), "skipped": len(mine) - len(todo),
            "written": written}


def shard_argv(root, source: str, task: str, episodes: int, shard: Shard, cfg: GenConfig = GenConfig(),
               progress: bool = True) -> list[str]:
    """The command line that runs one shard (the same entry point on every machine; no pickled arguments)."""
    argv = [sys.executable, "-m", "training.data.generate", "--source", source, "--task", task, "--episodes",
            str(episodes), "--shard", f"{shard.index}/{shard.count}", "--out", str(root), "--seed", str(cfg.seed),
            "--hw", f"{cfg.hw[0]}x{cfg.hw[1]}"]
    argv += ["--primitives", ",".join(cfg.primitives)]
    argv += [] if cfg.variation is not None else ["--no-variation"]
    return argv + ([] if cfg.defects else ["--no-defects"]) + ([] if progress else ["--no-progress"])


def run_local(root, source: str, task: str, episodes: int, workers: int, cfg: GenConfig = GenConfig(),
              progress: bool = True) -> list[int]:
    """``workers`` shard processes at once (each its own GL context); returns their exit codes."""
    EpisodeStore(root)  # created once, here: concurrent creators race on dataset.json's temporary file
    procs = [subprocess.Popen(shard_argv(root, source, task, episodes, Shard(i, workers), cfg, progress))
             for i in range(workers)]
    return [p.wait() for p in procs]
