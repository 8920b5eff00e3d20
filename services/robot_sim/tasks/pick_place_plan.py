"""Expert plan for pick_place: the right hand picks the block and puts it on the pad; the left arm rests."""

from __future__ import annotations

from services.robot_sim.tasks.grasp import pick, place
from services.robot_sim.tasks.pick_place import BLOCK_HALF
from services.robot_sim.tasks.script import Waypoint


def plan(scene, starts) -> dict:
    right = pick("block", lift_to_z=0.14) + place(lambda s: s.task.pad_xy(s.robot.data), BLOCK_HALF[2], 0.14)
    return {"left": [Waypoint(0.5, None, None, "rest")], "right": right}
