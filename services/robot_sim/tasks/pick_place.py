"""Short task for quick tests: pick up a block with the right hand and put it on a pad (5 + 5 points).

With ``objects="unseen"`` the red block is one of the held-out shapes in a held-out colour
(``object_sets``), drawn after the layout, and the instruction names it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from services.robot_sim.tasks.base import Subtask, Task
from services.robot_sim.tasks.object_sets import UNSEEN_SHAPES, check_object_set, draw_look
from services.robot_sim.tasks.objects import (
    add_free_box, add_free_shapes, add_target_pad, body_pose, rounded, set_free_pose, show_shape, yaw_of, yaw_quat,
)

BLOCK_HALF = (0.02, 0.045, 0.02)
PAD_HALF = (0.05, 0.05)
BLOCK_RANGE = {"x": (0.28, 0.36), "y": (-0.18, -0.10), "yaw": (-0.35, 0.35)}
PAD_RANGE = {"x": (0.28, 0.38), "y": (-0.02, 0.06)}
LIFT_M = 0.05
PLACE_TOL_M = 0.045


class PickPlace(Task):
    name = "pick_place"
    instruction = "pick up the red block with the right hand and put it on the green pad"
    object_categories = ("block", "pad")
    subtasks = (Subtask("grasp_lift", 5), Subtask("place", 5))
    max_steps = 330
    UNSEEN_INSTRUCTION = "pick up the {} with the right hand and put it on the green pad"

    def __init__(self, objects: str = "seen"):
        super().__init__()
        self.objects = check_object_set(objects)
        self._geom_names = ["block"]

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        if self.objects == "seen":
            add_free_box(spec, "block", BLOCK_HALF, 0.08, (0.85, 0.15, 0.12, 1.0))
        else:
            self._geom_names = add_free_shapes(spec, "block", UNSEEN_SHAPES[self.name], 0.08)
        add_target_pad(spec, "pad", PAD_HALF)

    def bind(self, model):
        super().bind(model)
        self._block_geoms = [model.geom(g).id for g in self._geom_names]
        self._block_geom = self._block_geoms[0]
        self._pad_mocap = model.body("pad").mocapid[0]

    def randomize(self, model, data, rng):
        u = lambda r: float(rng.uniform(*r))  # noqa: E731
        set_free_pose(model, data, "block", (u(BLOCK_RANGE["x"]), u(BLOCK_RANGE["y"]), BLOCK_HALF[2]),
                      yaw_quat(u(BLOCK_RANGE["yaw"])))
        data.mocap_pos[self._pad_mocap] = (u(PAD_RANGE["x"]), u(PAD_RANGE["y"]), 0.0005)
        if self.objects == "unseen":
            self.look = draw_look(rng, self.name)
            show_shape(model, self._block_geoms, self.look)
            self._block_geom = self._block_geoms[self.look.shape]
            self.instruction = self.UNSEEN_INSTRUCTION.format(self.look.describe())

    def pad_xy(self, data) -> np.ndarray:
        return data.mocap_pos[self._pad_mocap][:2].copy()

    def conditions(self, model, data) -> dict[str, bool]:
        pos, _ = body_pose(data, "block")
        lifted = pos[2] > BLOCK_HALF[2] + LIFT_M and self.robot_touches(data, self._block_geom)
        on_pad = np.linalg.norm(pos[:2] - self.pad_xy(data)) < PLACE_TOL_M and pos[2] < BLOCK_HALF[2] + 0.01
        released = not self.robot_touches(data, self._block_geom)
        return {"grasp_lift": bool(lifted), "place": bool(on_pad and released)}

    def layout(self, model, data) -> dict[str, float]:
        pos, rot = body_pose(data, "block")
        px, py = self.pad_xy(data)
        return rounded(block_x=pos[0], block_y=pos[1], block_yaw=yaw_of(rot), pad_x=px, pad_y=py)

    def diagnostics(self, model, data) -> dict[str, float | bool]:
        pos, _ = body_pose(data, "block")
        return {"block_to_pad_m": round(float(np.linalg.norm(pos[:2] - self.pad_xy(data))), 4),
                "block_height_m": round(float(pos[2] - BLOCK_HALF[2]), 4),
                "block_touched": bool(self.robot_touches(data, self._block_geom))}
