"""Long-horizon bimanual task in the spirit of the paper's Task I (Open-Box).

A box with a sliding lid stands on the table; a toy lies inside. The left hand grips the lid's handle and slides
the lid open (4 points), the right hand takes the toy out of the box (3) and puts it on the green pad (3).
Subtasks count in order; success = all three. The box, the toy and the pad are placed by seed. With
``objects="unseen"`` the toy is one of the held-out shapes in a held-out colour (``object_sets``), drawn after the
layout.

(A lid hinged on one edge was tried first: swinging it open with a rigid grip needs ~110 deg of wrist roll, which
the Piper's joint4/joint5 ranges do not give along the arc, so the lid slides on rails instead.)
"""

from __future__ import annotations

import mujoco
import numpy as np

from services.robot_sim.model import names
from services.robot_sim.tasks.base import Subtask, Task
from services.robot_sim.tasks.object_sets import UNSEEN_SHAPES, check_object_set, draw_look
from services.robot_sim.tasks.objects import (
    ENV, add_free_box, add_free_shapes, add_target_pad, body_pose, rounded, set_free_pose, show_shape, yaw_of,
    yaw_quat,
)

BOX_HALF = (0.115, 0.09)  # outer half extents in x, y [m]
WALL_H, WALL_T, FLOOR_T = 0.07, 0.008, 0.006
LID_T = 0.005  # lid half thickness
LID_HALF = (0.119, 0.098)
LID_TRAVEL = 0.20  # rail length along +y [m]
LID_OPEN_M = 0.15
POST_HALF = (0.006, 0.02, 0.008)
HANDLE_HALF = (0.018, 0.04, 0.013)
HANDLE_Z = LID_T + 2 * POST_HALF[2] + HANDLE_HALF[2]  # handle centre above the lid's centre plane
TOY_HALF = (0.02, 0.045, 0.02)
PAD_HALF = (0.05, 0.05)
BOX_RANGE = {"x": (0.34, 0.40), "y": (-0.02, 0.04)}
TOY_RANGE = {"dx": (-0.012, 0.012), "dy": (-0.02, 0.02), "yaw": (-0.3, 0.3)}
PAD_RANGE = {"x": (0.26, 0.36), "y": (-0.26, -0.18)}
BOX_RGBA, LID_RGBA = (0.72, 0.55, 0.35, 1.0), (0.78, 0.62, 0.40, 1.0)


class OpenBox(Task):
    name = "open_box"
    instruction = "slide the box lid open with the left hand, take the toy out with the right hand and put it on the green pad"
    object_categories = ("box", "lid", "toy", "pad")
    subtasks = (Subtask("open_lid", 4), Subtask("take_out", 3), Subtask("place", 3))
    max_steps = 900

    def __init__(self, objects: str = "seen"):
        super().__init__()
        self.objects = check_object_set(objects)
        self._geom_names = ["toy"]

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        box = spec.worldbody.add_body(name="box", pos=[0.37, 0.03, 0.0])
        hx, hy = BOX_HALF
        box_geom = {"type": mujoco.mjtGeom.mjGEOM_BOX, "rgba": list(BOX_RGBA), "friction": [0.6, 0.01, 0.001],
                    **ENV}
        box.add_geom(name="box_floor", pos=[0, 0, FLOOR_T / 2], size=[hx, hy, FLOOR_T / 2], **box_geom)
        for name, pos, size in (
            ("box_wall_front", (-hx + WALL_T / 2, 0, WALL_H / 2), (WALL_T / 2, hy, WALL_H / 2)),
            ("box_wall_back", (hx - WALL_T / 2, 0, WALL_H / 2), (WALL_T / 2, hy, WALL_H / 2)),
            ("box_wall_left", (0, hy - WALL_T / 2, WALL_H / 2), (hx, WALL_T / 2, WALL_H / 2)),
            ("box_wall_right", (0, -hy + WALL_T / 2, WALL_H / 2), (hx, WALL_T / 2, WALL_H / 2)),
        ):
            box.add_geom(name=name, pos=list(pos), size=list(size), **box_geom)
        # The lid rides on rails (a slide joint along +y) on top of the walls; only the hands touch it.
        lid = box.add_body(name="lid", pos=[0, 0, WALL_H + LID_T])
        lid.add_joint(name="lid_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], range=[0.0, LID_TRAVEL],
                      damping=2.0, frictionloss=0.3, armature=0.05)
        touch_only = {"contype": 0, "conaffinity": names.ROBOT_GEOM_GROUP}
        lid.add_geom(name="lid", type=mujoco.mjtGeom.mjGEOM_BOX, size=[*LID_HALF, LID_T], mass=0.12,
                     rgba=list(LID_RGBA), friction=[0.8, 0.01, 0.001], **touch_only)
        lid.add_geom(name="lid_post", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, LID_T + POST_HALF[2]],
                     size=list(POST_HALF), mass=0.005, rgba=[0.25, 0.35, 0.75, 1.0], **touch_only)
        lid.add_geom(name="lid_handle", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, HANDLE_Z],
                     size=list(HANDLE_HALF), mass=0.02, rgba=[0.25, 0.35, 0.75, 1.0], friction=[1.0, 0.01, 0.001],
                     condim=4, **touch_only)
        if self.objects == "seen":
            add_free_box(spec, "toy", TOY_HALF, 0.08, (0.9, 0.35, 0.6, 1.0))
        else:
            self._geom_names = add_free_shapes(spec, "toy", UNSEEN_SHAPES[self.name], 0.08)
        add_target_pad(spec, "pad", PAD_HALF)

    def bind(self, model):
        super().bind(model)
        self._box_body = model.body("box").id
        self._toy_geoms = [model.geom(g).id for g in self._geom_names]
        self._toy_geom = self._toy_geoms[0]
        self._pad_mocap = model.body("pad").mocapid[0]
        self._lid_qadr = model.jnt_qposadr[model.joint("lid_slide").id]

    def randomize(self, model, data, rng):
        u = lambda r: float(rng.uniform(*r))  # noqa: E731
        bx, by = u(BOX_RANGE["x"]), u(BOX_RANGE["y"])
        model.body_pos[self._box_body] = (bx, by, 0.0)  # the box is static: move it in the model
        data.qpos[self._lid_qadr] = 0.0
        toy = (bx + u(TOY_RANGE["dx"]), by + u(TOY_RANGE["dy"]), FLOOR_T + TOY_HALF[2] + 0.002)
        set_free_pose(model, data, "toy", toy, yaw_quat(u(TOY_RANGE["yaw"])))
        data.mocap_pos[self._pad_mocap] = (u(PAD_RANGE["x"]), u(PAD_RANGE["y"]), 0.0005)
        if self.objects == "unseen":
            self.look = draw_look(rng, self.name)
            show_shape(model, self._toy_geoms, self.look)
            self._toy_geom = self._toy_geoms[self.look.shape]

    # ---- scene queries (also used by the expert's plan)
    def pad_xy(self, data) -> np.ndarray:
        return data.mocap_pos[self._pad_mocap][:2].copy()

    def lid_opening(self, data) -> float:
        """How far the lid has slid open [m]."""
        return float(data.qpos[self._lid_qadr])

    def box_xy(self, model) -> np.ndarray:
        return model.body_pos[self._box_body][:2].copy()

    def toy_in_box(self, model, data) -> bool:
        pos, _ = body_pose(data, "toy")
        bxy = self.box_xy(model)
        return bool(np.all(np.abs(pos[:2] - bxy) < np.array(BOX_HALF)) and pos[2] < WALL_H + TOY_HALF[2])

    def conditions(self, model, data) -> dict[str, bool]:
        pos, _ = body_pose(data, "toy")
        held = self.robot_touches(data, self._toy_geom)
        out_of_box = pos[2] - TOY_HALF[2] > WALL_H + 0.01 and held
        on_pad = np.linalg.norm(pos[:2] - self.pad_xy(data)) < 0.045 and pos[2] < TOY_HALF[2] + 0.01
        return {"open_lid": self.lid_opening(data) > LID_OPEN_M, "take_out": bool(out_of_box),
                "place": bool(on_pad and not held)}

    def layout(self, model, data) -> dict[str, float]:
        bx, by = self.box_xy(model)
        pos, rot = body_pose(data, "toy")
        px, py = self.pad_xy(data)
        return rounded(box_x=bx, box_y=by, toy_dx=pos[0] - bx, toy_dy=pos[1] - by, toy_yaw=yaw_of(rot), pad_x=px,
                       pad_y=py)

    def diagnostics(self, model, data) -> dict[str, float | bool]:
        pos, _ = body_pose(data, "toy")
        pad = self.pad_xy(data)
        dx, dy = (float(v) for v in pos[:2] - pad)
        return {"lid_opening_m": round(self.lid_opening(data), 4),
                "toy_to_pad_m": round(float(np.hypot(dx, dy)), 4),
                # signed, in the world frame, and where the pad is: a policy that ignores the pad's position leaves
                # the toy where the pads are on average, so dx, dy then track -pad_x, -pad_y
                "toy_to_pad_dx_m": round(dx, 4), "toy_to_pad_dy_m": round(dy, 4),
                "pad_x_m": round(float(pad[0]), 4), "pad_y_m": round(float(pad[1]), 4),
                "toy_height_m": round(float(pos[2] - TOY_HALF[2]), 4),
                "toy_touched": bool(self.robot_touches(data, self._toy_geom))}
