"""HT (task ego) and G (glove) recordings: the target tasks done by the human avatar.

The plan is the scripted expert's: it runs on the physical robot (no rendering) for the scene of ``seed``, its
commands become palm poses and hand channels (``ExpertTrajectory.from_actions``), and a person with a drawn
``StyleDraw`` performs them in the same scene (``HumanScene``: robot hidden, objects following the hand).

  - HT: seen from the moving ego camera; hand tracking (the wrist pose itself, ~3 mm / 1 deg noise, 60 Hz,
    occasional tracking loss; finger channels from the tracked hand);
  - G: seen from the robot's three cameras (top fixed, the wrist cameras on the operator's wrists); VR controllers
    (the pivot and grip of ``OperatorGeometry``, ~1 mm / 0.5 deg, 90 Hz) and a data glove (6 channels, 1 % noise).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from services.robot_sim.avatar import SKIN_TONES, HumanScene
from services.robot_sim.config import SimConfig
from services.robot_sim.expert import Expert
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.tasks import make_task
from services.robot_sim.tasks.variation import OperatorVariation
from services.teleop.expert_replay import ExpertTrajectory, OperatorGeometry
from services.teleop.synthetic import SyntheticConfig
from training.data.generate.human import Rig, record
from training.data.generate.style import HumanStyle, StyleDraw, styled
from training.data.recording import HumanRecording

HAND_TRACKING = SyntheticConfig(rate_hz=60.0, position_noise_m=3e-3, rotation_noise_rad=0.02, finger_noise=0.04,
                                loss_rate_hz=0.05, loss_duration_s=0.3, drop_prob=0.01,
                                geometry=OperatorGeometry(pivot=(0.0, 0.0, 0.0), grip_rpy=(0.0, 0.0, 0.0)))
CONTROLLER_GLOVE = SyntheticConfig(rate_hz=90.0, position_noise_m=1e-3, rotation_noise_rad=0.008, finger_noise=0.01,
                                   loss_rate_hz=0.01, loss_duration_s=0.2, drop_prob=0.01)
EXPERT_TRIES = 3


def expert_plan(task: str, seed: int, tries: int = EXPERT_TRIES, variation: OperatorVariation | None = None
                ) -> tuple[np.ndarray, dict]:
    """The expert's commands (T, 24) for the scene of ``seed`` (physics, no rendering), with the operator-like
    ``variation`` seeded by the scene seed (None: the plan as written). A failed run is retried on a derived seed
    (``result["scene_seed"]`` says which scene the plan is for)."""
    result: dict = {}
    with MujocoRobot(SimConfig(task=task, render=False)) as robot:
        for k in range(tries):
            scene_seed = int(seed) + 7919 * k
            info = robot.reset(task, scene_seed)
            expert, actions = Expert(robot, variation=variation, seed=scene_seed), []
            while len(actions) < info["max_steps"] and not expert.done:
                actions.append(robot.send_joint_target(expert.act()))
            status = robot.task_status()
            result = {"expert_success": bool(status["success"]), "expert_score": int(status["score"]),
                      "scene_seed": scene_seed, "expert_steps": len(actions)}
            if status["success"]:
                break
    return np.array(actions), result


def tracker_for(source: str, seed: int) -> SyntheticConfig:
    """The source's tracker with this recording's tracking frame (a headset's world frame: a yaw and an offset)."""
    base = HAND_TRACKING if source in ("HT", "HB") else CONTROLLER_GLOVE
    rng = np.random.default_rng([seed, 13])
    geometry = dataclasses.replace(base.geometry, tracking_yaw=float(rng.uniform(-np.pi, np.pi)),
                                   tracking_offset=tuple(rng.uniform(-0.5, 0.5, 3).round(4).tolist()))
    return dataclasses.replace(base, geometry=geometry)


def make_task_recording(source: str, task: str, seed: int, hw=(96, 128), style: HumanStyle = HumanStyle(),
                        render: bool = True, variation: OperatorVariation | None = None) -> HumanRecording:
    """One HT or G recording of ``task`` for ``seed``; the person performs the expert's plan for the scene with
    ``variation`` (``expert_plan``)."""
    if source not in ("HT", "G"):
        raise ValueError(f"source: expected 'HT' or 'G', got {source!r}")
    actions, plan = expert_plan(task, seed, variation=variation)
    traj = ExpertTrajectory.from_actions(actions)
    draw = StyleDraw.sample(style, traj.duration, seed)
    rng = np.random.default_rng([seed, 5])
    skin = SKIN_TONES[int(rng.integers(len(SKIN_TONES)))]
    rig = Rig("ego" if source == "HT" else "robot", tracker_for(source, seed))
    t = make_task(task)
    with HumanScene(t, hw=hw, seed=plan["scene_seed"], skin=skin, renderer=render) as scene:
        return record(scene, styled(traj, draw, style), rig, source=source, instruction=t.instruction, seed=seed,
                      render=render, meta={"task": task, **plan, "style": draw.as_meta(), "skin": list(skin),
                            "plan_variation": None if variation is None else dataclasses.asdict(variation),
                            "object_categories": list(t.object_categories)})
