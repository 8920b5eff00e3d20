"""Episode requests (reset / status), run on the control thread between two ticks.

    {"op": "reset", "task": "<name>" | None, "seed": int | None} -> {"ok": True, "instruction", "tick", ...}
    {"op": "status"}                                             -> {"score", "success", "instruction", ...}

Backends that are episodic (the simulator) implement ``reset(task=None, seed=None) -> dict`` and
``task_status() -> dict``; a real robot that lacks them answers with a clear error.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from services.robot_sim.runtime.runtime import RobotRuntime

OPS = ("reset", "status")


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


def _task_status(rt: "RobotRuntime") -> dict:
    fn = getattr(rt.robot, "task_status", None)
    if fn is None:
        return {}
    return plain(fn())


def run_episode_op(rt: "RobotRuntime", req: dict) -> dict:
    op = req.get("op", "status")
    if op not in OPS:
        raise ValueError(f"op: unknown {op!r}; valid: {', '.join(OPS)}")
    if op == "reset":
        task, seed = req.get("task"), req.get("seed")
        if task is not None and not isinstance(task, str):
            raise ValueError(f"task: must be a string or null, got {type(task).__name__}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed: must be an integer or null, got {seed!r}")
        reset = getattr(rt.robot, "reset", None)
        if reset is None:
            raise RuntimeError(f"{type(rt.robot).__name__} is not episodic: it has no reset()")
        info = reset(task=task, seed=seed)
        d = rt.mux.force_release("episode reset")
        if d is not None:
            rt._decided(d)
        rt.executor.clear()
        rt.watchdog.forget()
        rt._teleop = None
        rt.sync_to_robot()
        rt.episode_step, rt.mode = 0, "idle"
        rt.counters["episode_resets"] += 1
        out = {"ok": True, "reset": plain(info or {})}
    else:
        out = {"ok": True}
    out.update(_task_status(rt))
    out.update({"instruction": str(getattr(rt.robot, "instruction", "") or ""), "tick": rt.tick_index,
                "step": rt.episode_step, "mode": rt.mode})
    return out
