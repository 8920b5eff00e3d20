"""One human demonstration as a raw ``HumanRecording``: the avatar plays a hand motion in a ``HumanScene``, objects
follow the grasping hand, the cameras film it (the moving ego camera, or the robot's three cameras), the tracker
reports its own noisy version of the motion, and a wrist sweep is recorded for the pivot calibration.

``Rig`` says how a source sees and senses: the cameras ("ego" or "robot"), the operator geometry (hand tracking:
the wrist itself, no pivot; controllers: the pivot and grip of ``OperatorGeometry``) and the tracker
(``SyntheticConfig``: rate, noise, tracking loss, finger-signal layout).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from services.robot_sim.avatar import HumanScene
from services.robot_sim.ego_camera import EgoCamera, EgoConfig
from services.robot_sim.model.frames import matrix_to_quat
from services.robot_sim.model.layout import EGO_FOVY_DEG
from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.synthetic import SyntheticConfig
from shared import action_layout as al
from training.data.curation_filters import laplacian_sharpness
from training.data.generate.follow import KinematicGrasp
from training.data.generate.style import pose_stream
from training.data.recording import HumanRecording

VIDEO_HZ = 30.0
ROBOT_CAMERAS = ("top", "wrist_left", "wrist_right")


@dataclass(frozen=True)
class Rig:
    view: str  # "ego" (head camera) or "robot" (the robot's three cameras)
    tracker: SyntheticConfig
    ego: EgoConfig = EgoConfig()

    def __post_init__(self):
        if self.view not in ("ego", "robot"):
            raise ValueError(f"view: expected 'ego' or 'robot', got {self.view!r}")


def visible(points, cam_pos, cam_rot, fovy_deg: float, aspect: float, margin: float = 0.0) -> bool:
    """All ``points`` inside the view frustum of a MuJoCo camera (looking along its -z, +y up)."""
    pc = (np.asarray(points, float) - cam_pos) @ np.asarray(cam_rot)
    depth = -pc[:, 2]
    ty = np.tan(np.radians(fovy_deg) / 2) * (1 - margin)
    return bool(np.all(depth > 0.05) and np.all(np.abs(pc[:, 1]) < ty * depth)
                and np.all(np.abs(pc[:, 0]) < ty * aspect * depth))


def record(scene: HumanScene, motion: ExpertTrajectory, rig: Rig, *, source: str, instruction: str, seed: int,
           meta: dict | None = None, render: bool = True) -> HumanRecording:
    """Play ``motion`` (palm poses + hand channels on the person's clock) in ``scene`` and record it."""
    ego = EgoCamera(rig.ego, seed=seed)
    grasp = KinematicGrasp(scene.model, scene.data)
    h, w = scene.config.image_hw
    main = "ego" if rig.view == "ego" else "top"
    fovy = EGO_FOVY_DEG if rig.view == "ego" else scene.config.camera_fovy_deg
    n = int(np.floor(motion.duration * VIDEO_HZ + 1e-9)) + 1
    frames: dict[str, list] = {}
    vis, head_pos, head_quat, sharp = [], [], [], []
    for k in range(n):
        t = k / VIDEO_HZ
        palms, hands = {}, {}
        for side in al.SIDES:
            p, r, m6 = motion.at(side, t)
            palms[side], hands[side] = (p, r), m6
        scene.pose(palms, hands)
        grasp.step(palms, hands)
        hp, hr = ego.pose(t)
        cams = {"ego": (hp, hr)} if rig.view == "ego" else {"top": scene.camera_pose("top"), **{
            f"wrist_{s}": scene.wrist_camera(s, *palms[s]) for s in al.SIDES}}
        points = [palms[s][0] + palms[s][1] @ np.array([-0.03, 0.0, 0.0]) for s in al.SIDES]
        vis.append(visible(points, *cams[main], fovy, w / h))
        head_pos.append(hp)
        head_quat.append(matrix_to_quat(hr))
        if render:
            imgs = scene.render(cams)
            for c, img in imgs.items():
                frames.setdefault(c, []).append(img)
            sharp.append(laplacian_sharpness(imgs[main]))
        else:
            sharp.append(0.0)
    stream = pose_stream(motion, rig.tracker, seed)
    sweep = pose_stream(motion.wrist_sweep(duration_s=2.0), dataclasses.replace(rig.tracker, loss_rate_hz=0.0),
                        seed + 1)
    g = rig.tracker.geometry
    meta = {**(meta or {}), "seed": int(seed), "view": rig.view, "grasps": grasp.grasps,
            "tracker": {"rate_hz": rig.tracker.rate_hz, "position_noise_m": rig.tracker.position_noise_m,
                        "rotation_noise_rad": rig.tracker.rotation_noise_rad, "finger_noise": rig.tracker.finger_noise,
                        "hand": rig.tracker.hand},
            "geometry": {"tracking_yaw": g.tracking_yaw, "pivot_true": list(g.pivot)},
            "calibration_sweep": {s: {"pos": stream_list(sweep["wrist_pos"][s]), "quat": stream_list(
                sweep["wrist_quat"][s])} for s in al.SIDES}}
    return HumanRecording(source=source, task=meta.get("task", ""), instruction=instruction, pose_t=stream["pose_t"],
                          wrist_pos=stream["wrist_pos"], wrist_quat=stream["wrist_quat"], tracked=stream["tracked"],
                          fingers=stream["fingers"], video_t=np.arange(n) / VIDEO_HZ, hands_visible=np.array(vis),
                          head_pos=np.array(head_pos), head_quat=np.array(head_quat), sharpness=np.array(sharp),
                          frames={c: np.stack(f) for c, f in frames.items()}, meta=meta)


def stream_list(a: np.ndarray) -> list:
    return np.round(np.asarray(a, float), 6).tolist()
