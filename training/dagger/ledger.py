"""Resumable collection: which seeds a store has already been through, and the run summary.

A DAgger store holds only the episodes kept (successful recoveries by default), so the seeds tried are also
appended to ``dagger_attempts.jsonl`` in the store's root, one JSON line per finished episode (fsynced). A rerun
skips a seed found in either (a kill between an episode's commit and its line leaves the episode: not redone).
"""

from __future__ import annotations

import collections
import json
import os
from pathlib import Path

from shared.episodes import EpisodeStore

LEDGER = "dagger_attempts.jsonl"


def done_seeds(store: EpisodeStore, task: str) -> set[int]:
    seeds = set()
    for i in store.episode_indices():
        meta = store.load(i).meta
        if meta.get("generator") == "dagger" and meta.get("task") == task and meta.get("seed") is not None:
            seeds.add(int(meta["seed"]))
    path = Path(store.root) / LEDGER
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue  # a line cut by a kill
            if row.get("task") == task and isinstance(row.get("seed"), int):
                seeds.add(row["seed"])
    return seeds


def append_attempt(store: EpisodeStore, result: dict) -> None:
    path = Path(store.root) / LEDGER
    with open(path, "a") as f:
        f.write(json.dumps(result, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def summarize(results: list[dict], skipped: list[int], wall_s: float) -> dict:
    """The run's figures: episodes run, detector fires by reason, takeovers engaged, recoveries succeeded,
    steps with intervention, episodes kept."""
    fires = collections.Counter(r["detector_reason"] for r in results if r.get("detector_reason"))
    engaged = [r for r in results if r.get("takeover_step") is not None]
    recovered = [r for r in engaged if r.get("success")]
    return {"episodes_run": len(results), "skipped_seeds": sorted(skipped),
            "detector_fires": dict(sorted(fires.items())),
            "plans_failed": sum(r.get("plan_ok") is False for r in results),
            "takeovers_engaged": len(engaged), "recoveries_succeeded": len(recovered),
            "recovery_success_rate": round(len(recovered) / len(engaged), 4) if engaged else None,
            "policy_successes": sum(bool(r.get("success")) and not r.get("detector_reason") for r in results),
            "intervention_steps": int(sum(r.get("intervention_steps", 0) for r in results)),
            "episodes_kept": sum(r.get("stored_index") is not None for r in results),
            "max_takeover_step_ratio": max((r.get("takeover_step_ratio", 0.0) for r in engaged), default=None),
            "wall_s": round(wall_s, 2),
            "wall_s_per_episode": round(wall_s / len(results), 2) if results else None}
