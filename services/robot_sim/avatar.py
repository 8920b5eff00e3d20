"""The human demonstrator: two primitive human hands (palm box, five two-segment capsule fingers, a forearm; skin
colours) in the robot's scene, with the robot left out of the picture. Human demos need no physics: the hands are
mocap bodies placed at given palm poses, the finger joints are set from hand commands, and ``mj_kinematics`` is all
that runs (objects are moved by the caller, e.g. following a grasping hand).

Hand frame = the robot's palm frame (``robot_model.kinematics`` "palm": the grasp point in front of the palm,
oriented like the hand base): fingers along +z, the palm facing +x, the thumb on the -y side of the left hand and
on the +y side of the right one. So a palm trajectory of the robot (``ExpertTrajectory``) drives the avatar as is.

    scene = HumanScene(task, hw=(96, 128), seed=3)       # robot hidden, avatar added, task randomised by seed
    scene.pose({"left": (p, R), ...}, {"left": m6, ...})  # m6: the 6 hand channels in [0, 1] (shared layout)
    scene.render({"ego": (pos, mat)})                       # cameras placed at given poses, robot not drawn
"""

from __future__ import annotations

import mujoco
import numpy as np

from shared import action_layout as al
from services.robot_sim.config import SimConfig
from services.robot_sim.model import names
from services.robot_sim.model.arm import ROBOT_VISUAL_GROUP
from services.robot_sim.model.frames import matrix_to_quat
from services.robot_sim.model.scene import build_spec
from services.robot_sim.mujoco_robot import to_joint_space
from services.robot_sim.rendering import SceneRenderer, Snapshot

AVATAR_GROUP = 2  # geom group of the avatar (visible by default; the robot is group 1, hidden here)
SKIN_TONES = ((0.96, 0.80, 0.69), (0.87, 0.67, 0.53), (0.76, 0.57, 0.42), (0.55, 0.38, 0.26), (0.36, 0.24, 0.16))
SLEEVE_RGBA = (0.20, 0.28, 0.45, 1.0)
PALM_CENTER, PALM_HALF = (-0.035, 0.0, -0.02), (0.011, 0.038, 0.045)
FINGER_Y = (0.027, 0.009, -0.009, -0.027)  # index, middle, ring, pinky across the palm (left hand: thumb at -y)
FINGER_LEN = ((0.045, 0.035), (0.05, 0.038), (0.047, 0.035), (0.037, 0.028))  # proximal, distal [m]
FINGER_R = 0.0085
FLEX = (1.45, 1.25)  # proximal and distal flexion at a closed channel [rad]
FINGERS = ("index", "middle", "ring", "pinky")


def palm_body(side: str) -> str:
    return f"avatar_{side}"


def _joint(side: str, finger: str, k: int) -> str:
    return f"avatar_{side}_{finger}_{k}"


def _capsule(body, length: float, radius: float, rgba) -> None:
    g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, length], size=[radius, 0, 0],
                      rgba=list(rgba), contype=0, conaffinity=0, mass=0.01)
    g.group = AVATAR_GROUP


def add_avatar(spec: mujoco.MjSpec, skin=SKIN_TONES[1]) -> None:
    """Two human hands as mocap bodies (parked under the table until posed); geoms touch nothing."""
    rgba = (*skin, 1.0)
    for side in al.SIDES:
        sign = -1.0 if side == "left" else 1.0  # thumb side
        hand = spec.worldbody.add_body(name=palm_body(side), pos=[0, 0, -1.0], mocap=True)
        g = hand.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(PALM_CENTER), size=list(PALM_HALF),
                          rgba=list(rgba), contype=0, conaffinity=0)
        g.group = AVATAR_GROUP
        wrist = hand.add_body(pos=[PALM_CENTER[0], 0, PALM_CENTER[2] - PALM_HALF[2]])
        _capsule(wrist, -0.02, 0.03, rgba)  # wrist
        sleeve = wrist.add_body(pos=[0, 0, -0.05])
        g = sleeve.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -0.18], size=[0.028, 0, 0],
                            rgba=list(SLEEVE_RGBA), contype=0, conaffinity=0, mass=0.01)
        g.group = AVATAR_GROUP
        top = PALM_CENTER[2] + PALM_HALF[2]
        for finger, y, (l1, l2) in zip(FINGERS, FINGER_Y, FINGER_LEN):
            parent = hand.add_body(pos=[PALM_CENTER[0] + 0.004, -sign * y, top])
            for k, length in enumerate((l1, l2)):
                parent.add_joint(name=_joint(side, finger, k), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                                 range=[0, 2.0])
                _capsule(parent, length, FINGER_R * (1.0 - 0.12 * k), rgba)
                parent = parent.add_body(pos=[0, 0, length])
        # the thumb: from the heel of the palm, out and forward; rotation swings it under the palm (+x)
        base = hand.add_body(pos=[PALM_CENTER[0] + 0.006, sign * 0.03, PALM_CENTER[2] - 0.02],
                             quat=list(matrix_to_quat(_thumb_frame(sign))))
        base.add_joint(name=_joint(side, "thumb", 0), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], range=[0, 1.6])
        parent = base
        for k, length in enumerate((0.04, 0.032)):
            parent.add_joint(name=_joint(side, "thumb", k + 1), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                             range=[0, 1.6])
            _capsule(parent, length, FINGER_R * 1.1, rgba)
            parent = parent.add_body(pos=[0, 0, length])


def _thumb_frame(sign: float) -> np.ndarray:
    z = np.array([0.25, sign * 0.65, 0.72])
    z /= np.linalg.norm(z)
    x = np.array([1.0, 0.0, 0.0]) - z * z[0]
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def finger_angles(m6) -> dict[str, tuple[float, ...]]:
    """Joint angles per digit from the 6 hand channels (thumb_rotation, thumb_flex, index, middle, ring, pinky)."""
    m = np.clip(np.asarray(m6, float), 0.0, 1.0)
    out = {"thumb": (1.2 * m[0], 0.9 * m[1], 0.8 * m[1])}
    for k, finger in enumerate(FINGERS):
        out[finger] = (FLEX[0] * m[2 + k], FLEX[1] * m[2 + k])
    return out


class HumanScene:
    """A task's scene with the avatar and the robot hidden; kinematics only. Owns its renderer (use ``with``)."""

    def __init__(self, task, hw: tuple[int, int] = (96, 128), seed: int = 0, skin=SKIN_TONES[1],
                 config: SimConfig | None = None, renderer: bool = True):
        self.task = task
        self.config = (config or SimConfig(task=task.name or "open_box")).with_(image_hw=tuple(hw))
        spec = build_spec(self.config, task)
        add_avatar(spec, skin)
        self.model = spec.compile()
        task.bind(self.model)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._mocap = {s: int(m.body(palm_body(s)).mocapid[0]) for s in al.SIDES}
        self._qadr = {(s, f, k): int(m.jnt_qposadr[m.joint(_joint(s, f, k)).id])
                      for s in al.SIDES for f in ("thumb", *FINGERS) for k in range(3 if f == "thumb" else 2)}
        jids = [m.joint(j).id for j in names.actuated_joints()]
        self._robot_qadr = m.jnt_qposadr[jids]
        self._cameras = {m.camera(i).name for i in range(m.ncam)}
        self.renderer = SceneRenderer(m, self.config.image_hw, self.config.gl_backend) if renderer else None
        self.reset(seed)
        self.wrist_camera_in_palm = {s: self._in_palm(s) for s in al.SIDES}

    def _in_palm(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """The robot's wrist camera in its palm frame (at rest): where a glove operator's wrist camera sits."""
        site = self.data.site(names.palm_site(side))
        r_palm = site.xmat.reshape(3, 3)
        pos, rot = self.camera_pose(f"wrist_{side}")
        return r_palm.T @ (pos - site.xpos), r_palm.T @ rot

    def wrist_camera(self, side: str, palm_pos, palm_rot) -> tuple[np.ndarray, np.ndarray]:
        """World pose of ``side``'s wrist camera for a hand at (palm_pos, palm_rot)."""
        p, r = self.wrist_camera_in_palm[side]
        return np.asarray(palm_pos) + np.asarray(palm_rot) @ p, np.asarray(palm_rot) @ r

    def reset(self, seed: int) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._robot_qadr] = to_joint_space(al.REST)
        self.task.randomize(m, d, np.random.default_rng(int(seed)))
        mujoco.mj_forward(m, d)

    def pose(self, palms: dict, hands: dict) -> None:
        """Place each hand: ``palms[side] = (position, 3x3 rotation)`` (palm frame, world), ``hands[side]`` the 6
        channels; then forward kinematics (objects keep the poses the caller gave them)."""
        d = self.data
        for side in al.SIDES:
            pos, rot = palms[side]
            d.mocap_pos[self._mocap[side]] = pos
            d.mocap_quat[self._mocap[side]] = matrix_to_quat(rot)
            for finger, angles in finger_angles(hands[side]).items():
                for k, a in enumerate(angles):
                    d.qpos[self._qadr[(side, finger, k)]] = a
        mujoco.mj_kinematics(self.model, d)

    def camera_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose of a model camera in the current state (fixed cameras; wrist cameras follow the robot)."""
        c = self.model.camera(name).id
        return self.data.cam_xpos[c].copy(), self.data.cam_xmat[c].reshape(3, 3).copy()

    def render(self, posed: dict[str, tuple]) -> dict[str, np.ndarray]:
        """{out_name: (position, 3x3 camera orientation)} -> RGB images; the robot's geoms are not drawn. A name of
        a model camera (top, wrist_left, ...) renders with that camera's field of view, any other with the ego's."""
        if self.renderer is None:
            raise RuntimeError("HumanScene was built with renderer=False")
        spec = {k: (k if k in self._cameras else names.EGO_CAMERA, p, r, (ROBOT_VISUAL_GROUP,))
                for k, (p, r) in posed.items()}
        return self.renderer.render(Snapshot.of(self.data), (), spec)

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
