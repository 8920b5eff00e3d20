"""Building blocks for task scenes: free rigid objects (a box, or one body holding the held-out shapes of
``object_sets``), mocap target pads, pose helpers for free joints."""

from __future__ import annotations

import mujoco
import numpy as np

from services.robot_sim.model import names
from services.robot_sim.tasks.object_sets import Look, Shape, hex_prism_vertices

OBJECT_FRICTION = (1.0, 0.01, 0.001)
ENV = {"contype": names.ENV_CONTYPE, "conaffinity": names.ENV_CONTYPE | names.ROBOT_GEOM_GROUP}


def add_free_box(spec: mujoco.MjSpec, name: str, half, mass: float, rgba, pos=(0.3, 0.0, 0.1)):
    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), mass=mass, rgba=list(rgba),
                  friction=list(OBJECT_FRICTION), condim=4, solref=[0.004, 1.0], **ENV)
    return body


def _shape_geom(spec: mujoco.MjSpec, body, geom: str, shape: Shape, mass: float) -> None:
    if shape.kind == "box":
        kind = {"type": mujoco.mjtGeom.mjGEOM_BOX, "size": list(shape.half)}
    elif shape.kind == "ellipsoid":
        kind = {"type": mujoco.mjtGeom.mjGEOM_ELLIPSOID, "size": list(shape.half)}
    elif shape.kind == "hex_prism":
        spec.add_mesh(name=f"{geom}_mesh", uservert=hex_prism_vertices(shape.half).ravel().tolist())
        kind = {"type": mujoco.mjtGeom.mjGEOM_MESH, "meshname": f"{geom}_mesh"}
    else:
        raise ValueError(f"shape.kind: unknown {shape.kind!r}; valid: box, ellipsoid, hex_prism")
    body.add_geom(name=geom, mass=mass, rgba=[0.5, 0.5, 0.5, 1.0], friction=list(OBJECT_FRICTION), condim=4,
                  solref=[0.004, 1.0], **kind, **ENV)


def add_free_shapes(spec: mujoco.MjSpec, name: str, shapes: tuple[Shape, ...], mass: float,
                    pos=(0.3, 0.0, 0.1)) -> list[str]:
    """One free body ``name`` holding a geom per shape (a task's ``object_sets.UNSEEN_SHAPES``), named
    ``{name}_{shape}``; ``show_shape`` makes one of them the object for an episode. Returns the geom names."""
    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_freejoint(name=f"{name}_free")
    geoms = [f"{name}_{s.name}" for s in shapes]
    for geom, shape in zip(geoms, shapes):
        _shape_geom(spec, body, geom, shape, mass / len(shapes))
    return geoms


def show_shape(model: mujoco.MjModel, geom_ids, look: Look) -> None:
    """Make ``geom_ids[look.shape]`` the object (collides, drawn in the look's colour); the others neither collide
    nor show (the body keeps the summed mass of all of them)."""
    for i, g in enumerate(geom_ids):
        on = i == look.shape
        model.geom_contype[g] = ENV["contype"] if on else 0
        model.geom_conaffinity[g] = ENV["conaffinity"] if on else 0
        model.geom_rgba[g] = look.rgba if on else (0.0, 0.0, 0.0, 0.0)


def add_target_pad(spec: mujoco.MjSpec, name: str, half_xy, rgba=(0.2, 0.7, 0.3, 1.0)):
    """A flat visual marker on the table top, moved per episode through its mocap body."""
    body = spec.worldbody.add_body(name=name, pos=[0.3, 0.0, 0.0005], mocap=True)
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[half_xy[0], half_xy[1], 0.0005],
                  rgba=list(rgba), contype=0, conaffinity=0)
    return body


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def yaw_of(rot: np.ndarray) -> float:
    """The heading [rad] of a body resting upright (its rotation matrix's x axis in the table plane)."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def rounded(**values) -> dict[str, float]:
    """Scene numbers as a task's ``layout`` / ``diagnostics`` report them: floats to 0.1 mm (or 1e-4 rad)."""
    return {k: round(float(v), 4) for k, v in values.items()}


def set_free_pose(model, data, body: str, pos, quat=(1, 0, 0, 0)) -> None:
    j = model.body(body).jntadr[0]
    adr, dadr = model.jnt_qposadr[j], model.jnt_dofadr[j]
    data.qpos[adr:adr + 3] = pos
    data.qpos[adr + 3:adr + 7] = quat
    data.qvel[dadr:dadr + 6] = 0.0


def body_pose(data, body: str) -> tuple[np.ndarray, np.ndarray]:
    b = data.body(body)
    return b.xpos.copy(), b.xmat.reshape(3, 3).copy()
