"""Task interface: objects added to the scene, seeded randomisation, sequential subtask scoring (10 points)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np

from services.robot_sim.model import names


@dataclass(frozen=True)
class Subtask:
    name: str
    points: int


class Task(ABC):
    """One scene + scoring rule. Subtasks count in order: one latches only after all earlier ones have."""

    name: str = ""
    instruction: str = ""
    object_categories: tuple[str, ...] = ()  # the kinds of object in the scene (the dataset table counts them)
    subtasks: tuple[Subtask, ...] = ()
    max_steps: int = 900  # default episode budget at 30 Hz

    def __init__(self):
        if sum(s.points for s in self.subtasks) != 10:
            raise ValueError(f"task {self.name}: subtask points must sum to 10")

    @abstractmethod
    def add_to_spec(self, spec: mujoco.MjSpec) -> None:
        """Add the task's bodies to the scene."""

    def bind(self, model: mujoco.MjModel) -> None:
        """Cache ids after compilation."""
        robot = [g for g in range(model.ngeom) if model.geom_contype[g] == names.ROBOT_GEOM_GROUP]
        self._robot_geom_set = frozenset(robot)

    @abstractmethod
    def randomize(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Place the objects for one episode (called after mj_resetData, before the settle steps)."""

    @abstractmethod
    def conditions(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, bool]:
        """The current (unlatched) truth of each subtask's condition, by subtask name."""

    def diagnostics(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float | bool]:
        """What the scoring reads, as numbers (why an episode failed: how far the object is from its target,
        whether the robot still touches it): ``MujocoRobot.task_diagnostics``, the episode API's status reply and
        every evaluation record carry it as ``diagnostics``. Not called per tick."""
        return {}

    def layout(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """Where the seed put things (object and target positions [m], yaws [rad]), read at an episode's start:
        what ``training.eval.difficulty`` sets beside per-seed success. Not called per tick."""
        return {}

    # ---- helpers for subclasses
    def robot_touches(self, data: mujoco.MjData, geom_ids) -> bool:
        ids = set(np.atleast_1d(geom_ids).tolist())
        for c in data.contact[: data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in ids and g2 in self._robot_geom_set) or (g2 in ids and g1 in self._robot_geom_set):
                return True
        return False

class Progress:
    """Latches subtask completion in order; score = points of latched subtasks."""

    def __init__(self, task: Task):
        self.task = task
        self.done = {s.name: False for s in task.subtasks}
        self.done_step: dict[str, int] = {}

    def update(self, model, data, step: int) -> None:
        if all(self.done.values()):
            return
        cond = self.task.conditions(model, data)
        for s in self.task.subtasks:
            if self.done[s.name]:
                continue
            if cond[s.name]:
                self.done[s.name] = True
                self.done_step[s.name] = step
            else:
                break

    @property
    def score(self) -> int:
        return sum(s.points for s in self.task.subtasks if self.done[s.name])

    @property
    def success(self) -> bool:
        return all(self.done.values())

    def status(self) -> dict:
        return {"task": self.task.name, "score": self.score, "success": self.success,
                "subtasks": dict(self.done), "points": {s.name: s.points for s in self.task.subtasks},
                "done_step": dict(self.done_step)}
