"""Piper arm in MuJoCo from the kinematic figures, with primitive geometry (capsules, cylinders, spheres)."""

from __future__ import annotations

import mujoco
import numpy as np

from robot_model.figures import PIPER, PIPER_COM, PIPER_INERTIA
from services.robot_sim.model import names
from services.robot_sim.model.frames import rpy_to_quat

ARM_RGBA = (0.22, 0.23, 0.25, 1.0)
JOINT_RGBA = (0.75, 0.75, 0.78, 1.0)
# (kind, fromto or pos, size, collides) per link, in the link's own frame.
_LINK_GEOMS = {
    "link1": [("sphere", (0, 0, 0), 0.045, False)],
    "link2": [("capsule", (0, 0, 0, 0.28503, 0, 0), 0.03, True)],
    "link3": [("capsule", (0, 0, 0, 0.021984, 0.25075, 0), 0.025, True)],
    "link4": [("sphere", (0, 0, 0), 0.03, True)],
    "link5": [("capsule", (0, 0, 0, 0, 0.091, 0.0014165), 0.024, True)],
    "link6": [("cylinder", (0, 0, 0, 0, 0, 0.015), 0.03, True)],
}
ARMATURE = (0.05, 0.05, 0.03, 0.01, 0.01, 0.01)  # reflected rotor inertia [kg m^2]
ROBOT_VISUAL_GROUP = 1  # geom group of every robot geom (for hiding the robot in a rendering)
JOINT_DAMPING = 0.0  # all damping comes from the PD law's Kd (paper eq. (18), Appendix A)


def _add_geom(body, kind: str, where, size: float, collides: bool, rgba) -> None:
    kinds = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
             "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "box": mujoco.mjtGeom.mjGEOM_BOX}
    g = body.add_geom(type=kinds[kind], rgba=rgba)
    if len(where) == 6:
        g.fromto = np.asarray(where, float)
        g.size = [size, 0, 0]
    else:
        g.pos = np.asarray(where, float)
        g.size = [size, size, size] if kind != "box" else list(size)
    robot_geom(g, collides)


def robot_geom(g, collides: bool, friction=(0.9, 0.01, 0.001)) -> None:
    """Robot geoms touch the environment but not each other (no self-collision)."""
    g.contype = names.ROBOT_GEOM_GROUP if collides else 0
    g.conaffinity = 0
    g.friction = list(friction)
    g.group = ROBOT_VISUAL_GROUP


def add_arm(spec: mujoco.MjSpec, side: str, base_pos, base_quat=(1, 0, 0, 0), gravcomp: bool = True):
    """Add one Piper arm (base fixed to the world). Returns the flange body (link6)."""
    base = spec.worldbody.add_body(name=f"{side}_base_link", pos=list(base_pos), quat=list(base_quat))
    g = base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, fromto=[0, 0, 0, 0, 0, 0.11], size=[0.05, 0, 0],
                      rgba=ARM_RGBA)
    robot_geom(g, False)
    parent = base
    for i, fig in enumerate(PIPER, start=1):
        link = f"link{i}"
        body = parent.add_body(name=names.link_body(side, i), pos=list(fig.xyz), quat=list(rpy_to_quat(fig.rpy)))
        body.explicitinertial = True
        body.mass = fig.mass
        body.ipos = list(PIPER_COM[link])
        body.inertia = list(PIPER_INERTIA[link])
        body.gravcomp = 1.0 if gravcomp else 0.0
        body.add_joint(name=names.arm_joint(side, fig.name), type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(fig.axis),
                       range=[fig.lower, fig.upper], armature=ARMATURE[i - 1], damping=JOINT_DAMPING)
        for kind, where, size, collides in _LINK_GEOMS[link]:
            _add_geom(body, kind, where, size, collides, JOINT_RGBA if kind == "sphere" else ARM_RGBA)
        parent = body
    return parent
