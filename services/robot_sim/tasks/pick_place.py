"""Short task for quick tests: pick up a block with the right hand and put it on a pad (5 + 5 points)."""

from __future__ import annotations

import mujoco
import numpy as np

from services.robot_sim.tasks.base import Subtask, Task
from services.robot_sim.tasks.objects import add_free_box, add_target_pad, body_pose, set_free_pose, yaw_quat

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

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        add_free_box(spec, "block", BLOCK_HALF, 0.08, (0.85, 0.15, 0.12, 1.0))
        add_target_pad(spec, "pad", PAD_HALF)

    def bind(self, model):
        super().bind(model)
        self._block_geom = model.geom("block").id
        self._pad_mocap = model.body("pad").mocapid[0]

    def randomize(self, model, data, rng):
        u = lambda r: float(rng.uniform(*r))  # noqa: E731
        set_free_pose(model, data, "block", (u(BLOCK_RANGE["x"]), u(BLOCK_RANGE["y"]), BLOCK_HALF[2]),
                      yaw_quat(u(BLOCK_RANGE["yaw"])))
        data.mocap_pos[self._pad_mocap] = (u(PAD_RANGE["x"]), u(PAD_RANGE["y"]), 0.0005)

    def pad_xy(self, data) -> np.ndarray:
        return data.mocap_pos[self._pad_mocap][:2].copy()

    def conditions(self, model, data) -> dict[str, bool]:
        pos, _ = body_pose(data, "block")
        lifted = pos[2] > BLOCK_HALF[2] + LIFT_M and self.robot_touches(data, self._block_geom)
        on_pad = np.linalg.norm(pos[:2] - self.pad_xy(data)) < PLACE_TOL_M and pos[2] < BLOCK_HALF[2] + 0.01
        released = not self.robot_touches(data, self._block_geom)
        return {"grasp_lift": bool(lifted), "place": bool(on_pad and released)}
