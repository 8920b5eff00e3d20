"""Assemble the bimanual scene: table, two Piper arms with Revo2 hands, cameras, PD actuators, task objects."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from robot_model.figures import ARM_BASES, HAND_CHANNEL_JOINTS, PIPER, REVO2
from shared import action_layout as al
from services.robot_sim.model import names
from services.robot_sim.model.arm import add_arm
from services.robot_sim.model.frames import look_at_matrix, matrix_to_quat
from services.robot_sim.model.hand import add_hand
from services.robot_sim.model.layout import (
    EGO_FOVY_DEG, HEAD_HOME, TABLE_CENTER_XY, TABLE_HALF, TABLE_TOP_Z, TOP_CAMERA, WRIST_CAMERA,
)

if TYPE_CHECKING:
    from services.robot_sim.config import SimConfig
    from services.robot_sim.tasks.base import Task


def _options(spec: mujoco.MjSpec, cfg: "SimConfig") -> None:
    spec.option.timestep = cfg.physics_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.iterations = 50
    h, w = cfg.image_hw
    spec.visual.global_.offwidth = max(int(w), 640)
    spec.visual.global_.offheight = max(int(h), 480)
    spec.visual.quality.shadowsize = 0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]


def _environment(spec: mujoco.MjSpec) -> None:
    wb = spec.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[0, 0, -0.75], size=[3, 3, 0.1],
                rgba=[0.35, 0.37, 0.4, 1], contype=0, conaffinity=0)
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[*TABLE_CENTER_XY, TABLE_TOP_Z - TABLE_HALF[2]],
                size=list(TABLE_HALF), rgba=[0.62, 0.5, 0.38, 1], friction=[0.8, 0.01, 0.001],
                contype=names.ENV_CONTYPE, conaffinity=names.ENV_CONTYPE | names.ROBOT_GEOM_GROUP)
    wb.add_light(name="sun", pos=[0.3, 0, 2.0], dir=[0, 0, -1], diffuse=[0.6, 0.6, 0.6], castshadow=False)


def _camera(body, name: str, eye, target, up=(0, 0, 1), fovy: float = 42.5) -> None:
    quat = matrix_to_quat(look_at_matrix(eye, target, up))
    body.add_camera(name=name, pos=list(eye), quat=list(quat), fovy=fovy)


def _actuators(spec: mujoco.MjSpec, cfg: "SimConfig") -> None:
    """The MIT PD law (paper eq. (18), Appendix A) as position servos: force = kp (ctrl - q) - kd qdot, clipped to
    +-torque_limit."""
    joint_range = {}
    for side in al.SIDES:
        for f in PIPER:
            joint_range[names.arm_joint(side, f.name)] = (f.lower, f.upper)
        for f in REVO2[side]:
            if f.name in HAND_CHANNEL_JOINTS:
                joint_range[names.hand_joint(side, f.name)] = (f.lower, f.upper)
    for i, (chan, joint) in enumerate(zip(al.NAMES, names.actuated_joints())):
        kp, kd, lim = cfg.kp[i], cfg.kd[i], cfg.torque_limit[i]
        a = spec.add_actuator(name=chan, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gain = np.zeros(10)
        gain[0] = kp
        bias = np.zeros(10)
        bias[1], bias[2] = -kp, -kd
        a.gainprm, a.biasprm = gain, bias
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = list(joint_range[joint])
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-lim, lim]


def build_spec(cfg: "SimConfig", task: "Task | None" = None) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # joint ranges in rad (camera fovy stays in degrees)
    spec.modelname = f"ew2d_bimanual_{cfg.task}"
    _options(spec, cfg)
    _environment(spec)
    for side in al.SIDES:
        flange = add_arm(spec, side, ARM_BASES[side], gravcomp=cfg.gravity_compensation)
        hand = add_hand(spec, flange, side, gravcomp=cfg.gravity_compensation)
        _camera(hand, f"wrist_{side}", fovy=cfg.camera_fovy_deg, **WRIST_CAMERA)
    _camera(spec.worldbody, "top", fovy=cfg.camera_fovy_deg, **TOP_CAMERA)
    _camera(spec.worldbody, names.EGO_CAMERA, fovy=EGO_FOVY_DEG, **HEAD_HOME)
    _actuators(spec, cfg)
    if task is not None:
        task.add_to_spec(spec)
    return spec


def build_model(cfg: "SimConfig", task: "Task | None" = None) -> mujoco.MjModel:
    return build_spec(cfg, task).compile()
