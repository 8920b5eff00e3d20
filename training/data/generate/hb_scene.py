"""The broad-ego scene (HB): a table cluttered with randomised primitive objects under varied light.

Fixed object slots (boxes, cylinders, spheres as free bodies, a mat as a mocap pad) are compiled once; each seed
draws how many are on the table, their sizes, colours and places, the table's and floor's colours and the light
(``randomize``), by writing the model's geom sizes / colours and light fields. Unused slots wait under the table.
Human demos need no physics: the objects only move when a hand carries them (``follow.KinematicGrasp``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from services.robot_sim.tasks.base import Subtask, Task
from services.robot_sim.tasks.objects import ENV, set_free_pose, yaw_quat

SHAPES = ("box",) * 4 + ("cylinder",) * 3 + ("sphere",) * 2
COLOURS = {"red": (0.85, 0.15, 0.12), "green": (0.2, 0.7, 0.25), "blue": (0.15, 0.3, 0.85),
           "yellow": (0.92, 0.82, 0.15),
           "orange": (0.95, 0.5, 0.1), "purple": (0.55, 0.25, 0.7), "white": (0.92, 0.92, 0.9),
           "black": (0.1, 0.1, 0.12), "pink": (0.95, 0.55, 0.7), "grey": (0.5, 0.5, 0.52), "brown": (0.45, 0.3, 0.18)}
TABLE_TONES = ((0.62, 0.5, 0.38), (0.85, 0.85, 0.82), (0.3, 0.32, 0.35), (0.5, 0.35, 0.25), (0.7, 0.75, 0.8))
WORK_X, WORK_Y = (0.24, 0.42), (-0.24, 0.24)  # where objects lie (within both arms' reach)
MAX_ON_TABLE = 7
CHEST_HALF = (0.07, 0.06, 0.03)  # the lidded box: half x, half y, half wall height


def slot_name(i: int) -> str:
    return f"obj{i}"


class BroadTable(Task):
    name = "broad"
    instruction = ""
    subtasks = (Subtask("done", 10),)
    max_steps = 900

    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        kinds = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
                 "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
        for i, shape in enumerate(SHAPES):
            body = spec.worldbody.add_body(name=slot_name(i), pos=[0.3, 0, -0.5])
            body.add_freejoint(name=f"{slot_name(i)}_free")
            body.add_geom(name=slot_name(i), type=kinds[shape], size=[0.02, 0.02, 0.02], mass=0.05,
                          rgba=[0.5, 0.5, 0.5, 1], **ENV)
        self._add_chest(spec)
        pad = spec.worldbody.add_body(name="mat", pos=[0.3, 0.0, 0.0005], mocap=True)
        pad.add_geom(name="mat", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.0005], rgba=[0.2, 0.7, 0.3, 1],
                     contype=0, conaffinity=0)

    @staticmethod
    def _add_chest(spec: mujoco.MjSpec) -> None:
        """A small box with a lid that slides along +y (its handle on top): the "open" primitive's object."""
        hx, hy, h, t = CHEST_HALF[0], CHEST_HALF[1], CHEST_HALF[2], 0.006
        box = spec.worldbody.add_body(name="chest", pos=[0.3, 0.0, -0.5])
        geom = {"type": mujoco.mjtGeom.mjGEOM_BOX, "rgba": [0.6, 0.45, 0.3, 1], **ENV}
        walls = (("floor", (0, 0, t / 2), (hx, hy, t / 2)),
                 ("front", (-hx + t / 2, 0, h), (t / 2, hy, h)), ("back", (hx - t / 2, 0, h), (t / 2, hy, h)),
                 ("left", (0, hy - t / 2, h), (hx, t / 2, h)), ("right", (0, -hy + t / 2, h), (hx, t / 2, h)))
        for name, pos, size in walls:
            box.add_geom(name=f"chest_{name}", pos=list(pos), size=list(size), **geom)
        lid = box.add_body(name="chest_lid", pos=[0, 0, 2 * h + 0.004])
        lid.add_joint(name="chest_lid_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], range=[0.0, 0.16])
        lid.add_geom(name="chest_lid", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx + 0.003, hy + 0.005, 0.004],
                     rgba=[0.7, 0.55, 0.35, 1], contype=0, conaffinity=0)
        lid.add_geom(name="chest_handle", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, 0.02], size=[0.015, 0.03, 0.01],
                     rgba=[0.25, 0.35, 0.75, 1], contype=0, conaffinity=0)

    def bind(self, model):
        super().bind(model)
        self._chest = model.body("chest").id
        self._lid_qadr = model.jnt_qposadr[model.joint("chest_lid_slide").id]
        self.chest: dict | None = None
        self._geoms = [model.geom(slot_name(i)).id for i in range(len(SHAPES))]
        self._mat = model.body("mat").mocapid[0]
        self._table, self._floor = model.geom("table").id, model.geom("floor").id
        self.objects: list[dict] = []
        self.mat: dict = {}

    def randomize(self, model, data, rng):
        """Draw the layout; ``self.objects`` lists what is on the table (slot, shape, colour, size, half height)."""
        model.geom_rgba[self._table][:3] = TABLE_TONES[int(rng.integers(len(TABLE_TONES)))]
        model.geom_rgba[self._floor][:3] = rng.uniform(0.2, 0.6, 3)
        model.light_diffuse[0] = rng.uniform(0.35, 0.9) * np.ones(3)
        model.light_dir[0] = np.array([*rng.uniform(-0.5, 0.5, 2), -1.0]) / np.linalg.norm([0.5, 0.5, 1.0])
        model.vis.headlight.ambient[:] = rng.uniform(0.2, 0.45)
        n = int(rng.integers(3, MAX_ON_TABLE + 1))
        chosen = rng.choice(len(SHAPES), size=n, replace=False)
        names_ = list(COLOURS)
        placed, self.objects = [], []
        for i in range(len(SHAPES)):
            set_free_pose(model, data, slot_name(i), (0.3, 0.0, -0.5))
        for i in chosen:
            shape, g = SHAPES[i], self._geoms[i]
            if shape == "box":
                size = np.array([rng.uniform(0.015, 0.025), rng.uniform(0.02, 0.045), rng.uniform(0.015, 0.03)])
                half_z = size[2]
            elif shape == "cylinder":
                size = np.array([rng.uniform(0.015, 0.025), rng.uniform(0.02, 0.04), 0.0])
                half_z = size[1]
            else:
                size = np.array([rng.uniform(0.018, 0.028), 0.0, 0.0])
                half_z = size[0]
            xy = self._free_spot(rng, placed)
            if xy is None:
                continue
            placed.append(xy)
            colour = names_[int(rng.integers(len(names_)))]
            model.geom_size[g] = size
            model.geom_rgba[g] = (*COLOURS[colour], 1.0)
            set_free_pose(model, data, slot_name(i), (*xy, half_z), yaw_quat(float(rng.uniform(-np.pi, np.pi))))
            self.objects.append({"slot": int(i), "body": slot_name(i), "shape": shape, "colour": colour,
                                 "xy": xy.tolist(), "half_z": float(half_z)})
        data.qpos[self._lid_qadr] = 0.0
        model.body_pos[self._chest] = (0.3, 0.0, -0.5)
        self.chest = None
        if rng.random() < 0.5:  # a lidded box in half of the layouts, left of centre (the left hand slides it)
            xy = self._free_spot(rng, placed, clearance=0.13, region=(WORK_X, (0.02, 0.14)))
            if xy is not None:
                placed.append(xy)
                model.body_pos[self._chest] = (*xy, 0.0)
                colour = names_[int(rng.integers(len(names_)))]
                for part in ("floor", "front", "back", "left", "right"):
                    model.geom_rgba[model.geom(f"chest_{part}").id][:3] = COLOURS[colour]
                self.chest = {"xy": xy.tolist(), "colour": colour,
                              "handle_z": float(2 * CHEST_HALF[2] + 0.004 + 0.02)}
        spot = self._free_spot(rng, placed, clearance=0.09)
        spot = spot if spot is not None else np.array([0.3, 0.0])
        mat_colour = names_[int(rng.integers(len(names_)))]
        data.mocap_pos[self._mat] = (*spot, 0.0005)
        model.geom_rgba[model.geom("mat").id][:3] = COLOURS[mat_colour]
        self.mat = {"xy": spot.tolist(), "colour": mat_colour}

    @staticmethod
    def _free_spot(rng, placed, clearance: float = 0.075, tries: int = 40, region=(WORK_X, WORK_Y)):
        for _ in range(tries):
            xy = np.array([rng.uniform(*region[0]), rng.uniform(*region[1])])
            if all(np.linalg.norm(xy - p) > clearance for p in placed):
                return xy
        return None

    def conditions(self, model, data) -> dict[str, bool]:
        return {"done": False}
