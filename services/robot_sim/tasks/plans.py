"""Expert plans by task name: each returns {side: [Waypoint, ...]}."""

from __future__ import annotations


def make(task: str, scene, starts) -> dict:
    if task == "pick_place":
        from services.robot_sim.tasks.pick_place_plan import plan  # noqa: PLC0415
    elif task == "open_box":
        from services.robot_sim.tasks.open_box_plan import plan  # noqa: PLC0415
    else:
        raise KeyError(f"no expert plan for task {task!r}; valid: open_box, pick_place")
    return plan(scene, starts)
