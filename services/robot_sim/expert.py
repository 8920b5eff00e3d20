"""Scripted IK expert (Pinocchio damped least squares) that solves the sim tasks; the robot-demo source.

``Expert(robot).act() -> q24`` once per control step (privileged access to the scene: object poses);
``run_expert_episode(config, seed, store=None)`` runs one episode in-process (no bus) and can record it into an
``EpisodeStore`` (source "R": images when rendering, q, the command actually sent, instruction, task, seed).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pinocchio as pin

from robot_model.kinematics import ArmKinematics
from shared import action_layout as al
from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.tasks import plans
from services.robot_sim.tasks.script import ArmScript
from services.robot_sim.tasks.variation import OperatorVariation, vary

RATE_MARGIN = 0.98  # the expert stays just inside the runtime's per-tick rate limit (robot_runtime.safety)
HAND_SLICES = {"left": al.LEFT_HAND, "right": al.RIGHT_HAND}
ARM_SLICES = {"left": al.LEFT_ARM, "right": al.RIGHT_ARM}


class Scene:
    """What a plan may look at: object poses, the task, shared flags between the two arms' scripts."""

    def __init__(self, robot: MujocoRobot):
        self.robot = robot
        self.flags: dict[str, Any] = {}
        self.scripts: dict[str, ArmScript] = {}

    @property
    def task(self):
        return self.robot.task

    def pose(self, body: str) -> pin.SE3:
        with self.robot.lock:
            b = self.robot.data.body(body)
            return pin.SE3(b.xmat.reshape(3, 3).copy(), b.xpos.copy())

    def joint(self, name: str) -> float:
        with self.robot.lock:
            return float(self.robot.data.joint(name).qpos[0])

    def label(self, side: str) -> str:
        return self.scripts[side].label


class Expert:
    """Per-step joint targets from the task's plan: palm waypoints -> IK (warm-started), hands interpolated.

    ``variation`` (an ``OperatorVariation``, seeded by ``seed``) makes each episode's plan operator-like: its pace,
    pauses and free-space targets vary (``services.robot_sim.tasks.variation``); None plays the plan as written."""

    def __init__(self, robot: MujocoRobot, variation: OperatorVariation | None = None, seed: int = 0):
        self.robot = robot
        self.kin = {side: ArmKinematics(side) for side in al.SIDES}
        self.scene = Scene(robot)
        q = robot.read_state().q
        self.q_cmd = q.copy()
        self.q_start = q.copy()
        starts = {s: (self.kin[s].fk(q[ARM_SLICES[s]]), q[HAND_SLICES[s]]) for s in al.SIDES}
        waypoints = plans.make(robot.task.name, self.scene, starts)
        if variation is not None:
            waypoints = {s: vary(wps, variation, np.random.default_rng([int(seed), al.SIDES.index(s), 31]))
                         for s, wps in waypoints.items()}
        self.scene.scripts = {s: ArmScript(wps, *starts[s]) for s, wps in waypoints.items()}
        self.ik_failures = 0
        self.rate_scaled = 0  # ticks the plan was slowed to respect the rate limit
        self.t = 0.0  # plan time
        self._joint_seg: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}

    @property
    def done(self) -> bool:
        return all(s.done for s in self.scene.scripts.values())

    def act(self) -> np.ndarray:
        """The next command, never faster than the robot runtime's safety rate limit: where the plan would move a
        joint more than ``RATE_MARGIN * MAX_RATE * dt`` in one tick, the step is scaled down to the limit and the
        plan's clock advances by the same fraction of a tick (the path is kept, only slowed), so what the expert
        records is what the runtime executes."""
        dt = self.robot.control_dt
        t_next = self.t + dt
        q = self._plan(t_next)
        step = q - self.q_cmd
        ratio = float(np.max(np.abs(step) / (RATE_MARGIN * al.MAX_RATE * dt)))
        if ratio > 1.0:
            q = self.q_cmd + step / ratio
            self.t += dt / ratio
            self.rate_scaled += 1
        else:
            self.t = t_next
        self.q_cmd = al.clip(q)
        return self.q_cmd.copy()

    def _plan(self, t: float) -> np.ndarray:
        """The plan's joint target at plan time ``t`` (palm waypoints through IK, hands interpolated)."""
        q = self.q_cmd.copy()
        for side, script in self.scene.scripts.items():
            pose, hand = script.target(self.scene, t)
            index, s, wp, end_pose = script.segment
            if script.done and script.waypoints and script.waypoints[-1].home:  # the plan ended at home: stay there
                q_arm = self.q_start[ARM_SLICES[side]].copy()
            elif wp is not None and wp.joint_space:
                seg = self._joint_seg.get(side)
                if seg is None or seg[0] != index:  # a new free-space segment: solve its end once
                    q_from = q[ARM_SLICES[side]].copy()
                    if wp.home:  # back to the start joints themselves, not another IK branch of their palm pose
                        q_to = self.q_start[ARM_SLICES[side]].copy()
                    else:
                        q_to, ok, _ = self.kin[side].ik_near(end_pose, q_from)
                        self.ik_failures += int(not ok)
                    seg = self._joint_seg[side] = (index, q_from, q_to)
                q_arm = seg[1] + s * (seg[2] - seg[1])
            else:
                q_arm, ok, _ = self.kin[side].ik(pose, q[ARM_SLICES[side]])
                self.ik_failures += int(not ok)
            q[ARM_SLICES[side]] = q_arm
            q[HAND_SLICES[side]] = np.clip(hand, 0.0, 1.0)
        return al.clip(q)


def run_expert_episode(config: SimConfig, seed: int, store=None, robot: MujocoRobot | None = None,
                       max_steps: int | None = None, stop_on_success: bool = False,
                       variation: OperatorVariation | None = None) -> dict:
    """One expert episode in-process; records to ``store`` (an ``EpisodeStore``) when given. ``variation``: the
    episode's operator-like variation (seeded by ``seed``; None: the plan as written)."""
    own = robot is None
    robot = robot or MujocoRobot(config.with_(seed=seed))
    try:
        robot.connect()
        info = robot.reset(config.task, seed)
        expert = Expert(robot, variation=variation, seed=seed)
        steps_max = max_steps or info["max_steps"]
        writer_cm = None
        if store is not None:
            writer_cm = store.begin_episode(source="R", instruction=robot.instruction, task=robot.task.name,
                                            seed=int(seed), robot_id=robot.robot_id, generator="scripted_expert",
                                            **({} if variation is None else
                                               {"variation": dataclasses.asdict(variation)}))
        writer = writer_cm.__enter__() if writer_cm is not None else None
        try:
            steps = 0
            while steps < steps_max and not expert.done:
                state = robot.read_state()
                images = robot.read_cameras() if (writer is not None and config.render) else None
                sent = robot.send_joint_target(expert.act())
                if writer is not None:
                    writer.add_step(q=state.q, dq=state.dq, action=sent, images=images)
                steps += 1
                if stop_on_success and robot.task_status()["success"]:
                    break
            status = robot.task_status()
            result = {"success": bool(status["success"]), "score": int(status["score"]), "steps": steps,
                      "subtasks": status["subtasks"], "seed": int(seed), "ik_failures": expert.ik_failures,
                      "diagnostics": robot.task_diagnostics()}
            if writer is not None:
                writer.set_meta(success=result["success"], score=result["score"], subtasks=status["subtasks"])
        except BaseException as e:
            if writer_cm is not None:
                writer_cm.__exit__(type(e), e, e.__traceback__)
            raise
        if writer_cm is not None:
            writer_cm.__exit__(None, None, None)
        return result
    finally:
        if own:
            robot.close()
