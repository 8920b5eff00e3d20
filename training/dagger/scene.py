"""What the DAgger loop reads of a simulated robot (privileged access): the detector's sample and the full
physics state, so a second simulator (a "shadow", same task and seed) can continue from exactly where a policy
left the scene and the scripted expert can be tried there before the operator replays it.

``SceneState`` is plain data (lists of floats, dicts of bools): it crosses a process boundary in the episode
API's reply (``scene_robot.SceneReportingRobot``) as well as it is used in-process.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import mujoco
import numpy as np

from robot_model.kinematics import ArmKinematics
from services.robot_sim.mujoco_robot import MujocoRobot
from shared import action_layout as al
from training.dagger.detector import TaskSample

OBJECTS = {"pick_place": "block", "open_box": "toy"}  # the object each task's hand must carry
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION  # qpos, qvel, act, warm start, ctrl, mocap, time, ...


def task_object(task: str) -> str:
    try:
        return OBJECTS[task]
    except KeyError:
        raise KeyError(f"no task object known for task {task!r}; valid: {', '.join(sorted(OBJECTS))}") from None


def object_held(robot: MujocoRobot) -> bool:
    """The robot touches the task's object now (the contact test the task conditions use for 'held')."""
    with robot.lock:
        gid = robot.model.geom(task_object(robot.task.name)).id
        return bool(robot.task.robot_touches(robot.data, gid))


@lru_cache(maxsize=None)
def _palm_kinematics(side: str) -> ArmKinematics:
    return ArmKinematics(side)


def arm_gap(q: np.ndarray, command: np.ndarray) -> float:
    """The largest distance over the two arms between the palm at the commanded and at the measured arm joints [m]
    (the arm's own FK: what a real robot knows too; 24-channel robot-unit vectors)."""
    q, command = np.asarray(q, float), np.asarray(command, float)
    if q.shape != (al.ACTION_DIM,) or command.shape != (al.ACTION_DIM,):
        raise ValueError(f"q and command: ({al.ACTION_DIM},) each, got {q.shape} and {command.shape}")
    gaps = []
    for side, sl in (("left", al.LEFT_ARM), ("right", al.RIGHT_ARM)):
        kin = _palm_kinematics(side)
        gaps.append(float(np.linalg.norm(kin.fk(command[sl]).translation - kin.fk(q[sl]).translation)))
    return max(gaps)


def robot_arm_gap(robot: MujocoRobot) -> float:
    """``arm_gap`` of the robot's measured joints and the command it executes now."""
    state = robot.read_state()
    return arm_gap(state.q, state.last_command)


def task_sample(robot: MujocoRobot) -> TaskSample:
    return TaskSample.from_status(robot.task_status(), held=object_held(robot), arm_gap_m=robot_arm_gap(robot))


@dataclass(frozen=True)
class SceneState:
    task: str
    seed: int
    step: int
    physics: list[float]  # mj_getState(STATE_SPEC)
    done: dict[str, bool]  # latched subtasks
    done_step: dict[str, int]
    command: list[float]  # the command the robot executes now (24)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "SceneState":
        for name in ("task", "seed", "step", "physics", "done", "done_step", "command"):
            if name not in d:
                raise ValueError(f"scene.{name}: missing (got keys {sorted(d)})")
        return cls(str(d["task"]), int(d["seed"]), int(d["step"]), [float(v) for v in d["physics"]],
                   {str(k): bool(v) for k, v in d["done"].items()},
                   {str(k): int(v) for k, v in d["done_step"].items()}, [float(v) for v in d["command"]])


def capture(robot: MujocoRobot, command=None, status: dict | None = None) -> SceneState:
    """The robot's physics state; ``command``: the robot's current command (default: its last one sent);
    ``status``: its ``task_status()`` when the caller has it (a subclass's own ``task_status`` passes it)."""
    with robot.lock:
        m, d = robot.model, robot.data
        buf = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
        mujoco.mj_getState(m, d, buf, STATE_SPEC)
        status = robot.task_status() if status is None else status
        cmd = robot.read_state().last_command if command is None else command
    return SceneState(status["task"], int(status["seed"]), int(status["step"]), buf.tolist(),
                      dict(status["subtasks"]), dict(status["done_step"]), np.asarray(cmd, float).tolist())


def restore(shadow: MujocoRobot, state: SceneState) -> None:
    """Put ``shadow`` (any MujocoRobot) into ``state``: reset to the task and seed (static layout, e.g. the box
    position, comes from the seed), then the physics state and the latched subtasks."""
    shadow.reset(state.task, state.seed)
    with shadow.lock:
        m, d = shadow.model, shadow.data
        buf = np.asarray(state.physics, float)
        if buf.shape != (mujoco.mj_stateSize(m, STATE_SPEC),):
            raise ValueError(f"scene.physics: {buf.shape[0]} values, the {state.task} model needs "
                             f"{mujoco.mj_stateSize(m, STATE_SPEC)}")
        mujoco.mj_setState(m, d, buf, STATE_SPEC)
        mujoco.mj_forward(m, d)
        shadow.progress.done.update(state.done)
        shadow.progress.done_step.update(state.done_step)
