"""Resumable evaluation: every finished episode is appended to ``<out>/episodes.jsonl`` under the key of what was
evaluated, so a killed evaluation (or one widened from 10 to 20 seeds) runs only the seeds it does not have yet.

    {"key": {"evaluator", "task", "objects", "checkpoint_sha256", "policy_id", "settings"}, "episode": {...}}

The key names the checkpoint by content (sha256), not by path, so a moved run folder still matches and a retrained
checkpoint at the same path does not. Lock-step episodes are independent of the order and company they run in
(the policy's noise is seeded per observation, the scene per episode seed; tested), so a reused episode is the one
a fresh run would give. The key does not name the code version: after a change to the simulator, the runtime or
the evaluator, evaluate into a new folder or with ``--fresh``. A torn last line (a kill mid-write) is skipped, lines of another key are kept in the file
but not reused.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from training.digest import file_digest

JOURNAL = "episodes.jsonl"
_EPISODE_KEYS = {"seed", "score", "success", "steps", "subtasks", "wall_s"}


def checkpoint_sha256(path: str | Path | None) -> str | None:
    """The sha256 of a checkpoint file (None for the scripted expert or an in-memory policy)."""
    if path is None or not Path(path).is_file():
        return None
    return file_digest(path)[1]


# options added after journals were written, at the value every earlier episode ran with: left out of the key there,
# so those journals still match
_LATER_OPTIONS = {"noise_scale": 1.0}


def options_settings(options) -> dict:
    """An evaluator's options (a dataclass) as the journal key's settings."""
    d = dataclasses.asdict(options)
    for name, old in _LATER_OPTIONS.items():
        if name in d and d[name] == old:
            del d[name]
    return d


def eval_key(evaluator: str, task: str, objects: str, checkpoint_sha: str | None, policy_id: str,
             settings: dict) -> dict[str, Any]:
    """What a journal entry must match to be reused (settings through JSON, so tuples compare as lists)."""
    return json.loads(json.dumps({"evaluator": evaluator, "task": task, "objects": objects,
                                  "checkpoint_sha256": checkpoint_sha, "policy_id": policy_id,
                                  "settings": settings}))


def _valid_episode(ep: Any) -> bool:
    return (isinstance(ep, dict) and _EPISODE_KEYS <= set(ep) and isinstance(ep["seed"], int)
            and isinstance(ep["score"], int) and isinstance(ep["success"], bool))


class EvalJournal:
    """The episodes of one key found in ``out_dir``'s journal, and appending new ones (flushed and fsynced)."""

    def __init__(self, out_dir: str | Path, key: dict[str, Any]):
        self.path = Path(out_dir) / JOURNAL
        self.key = key
        self.episodes: dict[int, dict] = {}
        self.other_key_lines = 0
        self.torn_lines = 0
        if self.path.is_file():
            self._load()

    def _load(self) -> None:
        for line in self.path.read_text().splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                self.torn_lines += 1
                continue
            if not isinstance(entry, dict) or not _valid_episode(entry.get("episode")):
                self.torn_lines += 1
            elif entry.get("key") != self.key:
                self.other_key_lines += 1
            else:
                self.episodes[entry["episode"]["seed"]] = entry["episode"]

    def get(self, seed: int) -> dict | None:
        return self.episodes.get(int(seed))

    def add(self, episode: dict) -> None:
        if not _valid_episode(episode):
            raise ValueError(f"episode: not an episode record: {episode!r}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        prefix = ""
        if self.path.is_file() and self.path.stat().st_size:
            with open(self.path, "rb") as f:  # a torn last line must not swallow this one
                f.seek(-1, os.SEEK_END)
                prefix = "" if f.read(1) == b"\n" else "\n"
        with open(self.path, "a") as f:
            f.write(prefix + json.dumps({"key": self.key, "episode": episode}) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.episodes[int(episode["seed"])] = episode

    def describe(self) -> str:
        bits = [f"{len(self.episodes)} episode(s) reusable"]
        if self.other_key_lines:
            bits.append(f"{self.other_key_lines} of another checkpoint/settings ignored")
        if self.torn_lines:
            bits.append(f"{self.torn_lines} unreadable line(s) skipped")
        return f"{self.path}: " + ", ".join(bits)


def set_aside(out_dir: str | Path) -> Path | None:
    """Rename ``out_dir``'s journal to ``episodes.jsonl.<n>`` (the first free n) so the next run starts afresh and
    the old episodes stay on disk; the new name, or None when there was none."""
    path = Path(out_dir) / JOURNAL
    if not path.is_file():
        return None
    n = 1
    while path.with_name(f"{JOURNAL}.{n}").exists():
        n += 1
    target = path.with_name(f"{JOURNAL}.{n}")
    os.replace(path, target)
    return target
