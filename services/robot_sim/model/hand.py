"""Revo2 hand in MuJoCo: 6 driven joints, 5 mimic followers as joint equality constraints, primitive geometry.

Hand frame (from the figures): fingers extend along +z, the palm faces +x, the thumb sits on the -y side of the
left hand and on the +y side of the right hand.
"""

from __future__ import annotations

import mujoco
import numpy as np

from robot_model.figures import HAND_BASE_MASS, MOUNT_POS, MOUNT_RPY, PALM_SITE_POS, REVO2, TIP
from services.robot_sim.model import names
from services.robot_sim.model.arm import robot_geom
from services.robot_sim.model.frames import rpy_to_quat

HAND_RGBA = (0.86, 0.86, 0.84, 1.0)
PAD_RGBA = (0.30, 0.30, 0.32, 1.0)
FINGER_FRICTION = (1.6, 0.02, 0.002)
HAND_ARMATURE = 0.002
_RADIUS = {"thumb_metacarpal": 0.009, "thumb_proximal": 0.0095, "thumb_distal": 0.0085}


def _segment(side: str, jname: str, figs) -> tuple[float, float, float]:
    """End point of a segment in its own frame: the next joint's origin, or the fingertip."""
    child = [f for f in figs if f.parent == jname]
    if child:
        return child[0].xyz
    return TIP[side][jname.split("_")[0]]


def add_hand(spec: mujoco.MjSpec, flange, side: str, gravcomp: bool = True, eq_solref=(0.004, 1.0)):
    """Attach a Revo2 hand to ``flange``; returns the hand base body."""
    figs = REVO2[side]
    base = flange.add_body(name=names.hand_body(side), pos=list(MOUNT_POS), quat=list(rpy_to_quat(MOUNT_RPY)))
    base.explicitinertial = True
    base.mass, base.ipos, base.inertia = HAND_BASE_MASS, [-0.005, 0, 0.052], [2.1e-4, 1.45e-4, 8e-5]
    base.gravcomp = 1.0 if gravcomp else 0.0
    palm = base.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[-0.004, 0, 0.044], size=[0.013, 0.037, 0.042],
                         rgba=HAND_RGBA)
    robot_geom(palm, True, FINGER_FRICTION)
    pad = base.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.0105, 0, 0.05], size=[0.0015, 0.03, 0.03],
                        rgba=PAD_RGBA)
    robot_geom(pad, True, FINGER_FRICTION)
    base.add_site(name=names.palm_site(side), pos=list(PALM_SITE_POS), size=[0.005, 0, 0], rgba=[1, 0, 0, 0])
    bodies = {"base": base}
    for fig in figs:
        body = bodies[fig.parent].add_body(name=names.hand_body(side, fig.name), pos=list(fig.xyz),
                                           quat=list(rpy_to_quat(fig.rpy)))
        body.explicitinertial = True
        body.mass = fig.mass
        end = np.asarray(_segment(side, fig.name, figs), float)
        body.ipos = list(end / 2)
        body.inertia = [2e-7, 2e-7, 2e-7]
        body.gravcomp = 1.0 if gravcomp else 0.0
        body.add_joint(name=names.hand_joint(side, fig.name), type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(fig.axis),
                       range=[fig.lower, fig.upper], armature=HAND_ARMATURE)
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *end],
                          size=[_RADIUS.get(fig.name, 0.0085 if fig.name.endswith("proximal") else 0.0078), 0, 0],
                          rgba=HAND_RGBA)
        robot_geom(g, True, FINGER_FRICTION)
        if fig.name.endswith("distal"):
            body.add_site(name=names.tip_site(side, fig.name.split("_")[0]), pos=list(end), size=[0.004, 0, 0],
                          rgba=[0, 0, 1, 0])
        bodies[fig.name] = body
    for follower, leader, mult in names.mimic_joints(side):
        data = np.zeros(12)
        data[1] = mult  # follower = mult * leader (polycoef a0 + a1 q + ...)
        spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=follower, name2=leader, data=data,
                          solref=list(eq_solref))
    return base
