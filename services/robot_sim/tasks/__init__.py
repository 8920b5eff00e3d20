"""Sim tasks: a registry by name (unknown names list the valid ones)."""

from __future__ import annotations

from services.robot_sim.tasks.base import Progress, Subtask, Task


def _registry() -> dict[str, type[Task]]:
    from services.robot_sim.tasks.open_box import OpenBox  # noqa: PLC0415
    from services.robot_sim.tasks.pick_place import PickPlace  # noqa: PLC0415

    return {"open_box": OpenBox, "pick_place": PickPlace}


def task_names() -> tuple[str, ...]:
    return tuple(sorted(_registry()))


def make_task(name: str, objects: str = "seen") -> Task:
    """The task ``name`` with the object set ``objects`` (``object_sets.OBJECT_SETS``: "seen" or "unseen")."""
    reg = _registry()
    if name not in reg:
        raise KeyError(f"unknown task {name!r}; valid: {', '.join(sorted(reg))}")
    return reg[name](objects=objects)


__all__ = ["Progress", "Subtask", "Task", "make_task", "task_names"]
