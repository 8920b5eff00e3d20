"""Episode requests (reset / status), parsed and validated here; ``RobotRuntime`` runs them on the control thread.

    {"op": "reset", "task": "<name>" | None, "seed": int | None} -> {"ok": True, "reset": {...}, "instruction", ...}
    {"op": "status"}                                             -> {"ok": True, "score", "success", "instruction", ...}

Only a ``shared.hal.EpisodicRobot`` (the simulator) can reset; any other robot answers a reset with an error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

OPS = ("reset", "status")
FIELDS = ("op", "task", "seed")


@dataclass(frozen=True)
class EpisodeRequest:
    op: str  # one of OPS
    task: str | None = None
    seed: int | None = None


def parse_request(req: dict) -> EpisodeRequest:
    """Validate an episode request; ValueError naming the bad field."""
    if not isinstance(req, dict):
        raise ValueError(f"request: must be a mapping, got {type(req).__name__}")
    unknown = sorted(str(k) for k in req if k not in FIELDS)
    if unknown:  # a typo ("sed") must not reset with the default seed, a stray message not read as a status
        raise ValueError(f"{unknown[0]}: unknown field; valid: {', '.join(FIELDS)}")
    op = req.get("op", "status")
    if op not in OPS:
        raise ValueError(f"op: unknown {op!r}; valid: {', '.join(OPS)}")
    task, seed = req.get("task"), req.get("seed")
    if task is not None and not isinstance(task, str):
        raise ValueError(f"task: must be a string or null, got {type(task).__name__}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ValueError(f"seed: must be an integer or null, got {seed!r}")
    return EpisodeRequest(op, task, seed)


def plain(v: Any) -> Any:
    """Make a backend's reply msgpack-friendly (numpy scalars/arrays to Python, keys to str)."""
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if v is None or isinstance(v, (bool, int, float, str, bytes)):
        return v
    return str(v)
