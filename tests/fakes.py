"""Minimal in-process HAL backends for unit tests of runtime logic (robot_sim's own tests use MuJoCo).

``FakeRobot`` is a plain ``RobotInterface`` (like a real driver: no episodes); ``FakeEpisodicRobot`` is an
``EpisodicRobot`` (like the simulator). First-order joint dynamics: each tick q moves a fraction ``alpha`` of the
way to the last target.
"""

from __future__ import annotations

import time

import numpy as np

from shared import action_layout as al
from shared.hal import EpisodicRobot, RobotInterface, RobotState


class FakeRobot(RobotInterface):
    def __init__(self, robot_id: str = "fake0", alpha: float = 0.5, cameras=("top",), image_hw=(24, 32)):
        self.robot_id, self.alpha = robot_id, alpha
        self._cameras, self._hw = tuple(cameras), image_hw
        self._connected = False
        self.q = al.REST.copy()
        self.dq = np.zeros(al.ACTION_DIM)
        self.last = al.REST.copy()
        self.sent: list[np.ndarray] = []

    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def camera_names(self) -> tuple[str, ...]:
        return self._cameras

    def read_state(self) -> RobotState:
        return RobotState(q=self.q.copy(), dq=self.dq.copy(), last_command=self.last.copy(), stamp_ns=time.time_ns())

    def read_cameras(self) -> dict[str, np.ndarray]:
        level = int(np.clip(self.q[0] * 40 + 128, 0, 255))
        return {c: np.full((*self._hw, 3), level, np.uint8) for c in self._cameras}

    def _send(self, q_target: np.ndarray) -> np.ndarray:
        prev = self.q.copy()
        self.q = self.q + self.alpha * (q_target - self.q)
        self.dq = (self.q - prev) / self.control_dt
        self.last = q_target.copy()
        self.sent.append(q_target.copy())
        return q_target


class FakeEpisodicRobot(FakeRobot, EpisodicRobot):
    """A FakeRobot with episodes: reset puts the arms back at rest; the score counts the commands sent."""

    def __init__(self, *args, task: str = "reach", **kwargs):
        super().__init__(*args, **kwargs)
        self.task, self.seed, self.resets = task, 0, 0

    def reset(self, task: str | None = None, seed: int | None = None) -> dict:
        self.task = task or self.task
        self.seed = self.seed if seed is None else seed
        self.q, self.dq, self.last = al.REST.copy(), np.zeros(al.ACTION_DIM), al.REST.copy()
        self.sent.clear()
        self.resets += 1
        return {"task": self.task, "seed": np.int64(self.seed), "instruction": self.instruction}

    def task_status(self) -> dict:
        return {"score": np.float32(len(self.sent)), "success": False, "seed": self.seed}

    @property
    def instruction(self) -> str:
        return f"do the {self.task} task"
