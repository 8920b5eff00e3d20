"""Hardware-abstraction layer: the interfaces the robot runtime (``robot_runtime``) sees.

``RobotInterface`` is what every backend implements: the MuJoCo emulator (``services.robot_sim``) and a real
Piper + Revo2 driver alike. ``EpisodicRobot`` adds episodes (reset by task and seed, a score, a language
instruction); only the simulator is one, and the runtime answers an episode reset on any other robot with an
error. Joint vectors use the shared action layout (``shared.action_layout``, the action space A_t of paper
eq. (6)): 24 values, arms in rad, hands normalised to [0, 1]. Images are RGB uint8 (H, W, 3).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from shared import action_layout as al


@dataclass(frozen=True)
class JointLimits:
    lower: np.ndarray
    upper: np.ndarray
    max_rate: np.ndarray  # per-second rate limit per channel

    @classmethod
    def default(cls) -> "JointLimits":
        return cls(al.LOWER.copy(), al.UPPER.copy(), al.MAX_RATE.copy())

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)


@dataclass
class RobotState:
    """Measured state at ``stamp_ns``: positions, velocities, the command last applied."""

    q: np.ndarray
    dq: np.ndarray
    last_command: np.ndarray
    stamp_ns: int = field(default_factory=time.time_ns)


class RobotInterface(ABC):
    """A bimanual robot with 24 command channels and named cameras. Use with ``with``."""

    robot_id: str = "robot0"

    # ---- lifecycle
    @abstractmethod
    def connect(self) -> None:
        """Open the connection (or start the simulator). Idempotent."""

    @abstractmethod
    def close(self) -> None:
        """Release the hardware; safe to call twice."""

    @property
    @abstractmethod
    def is_connected(self) -> bool: ...

    # ---- description
    def joint_names(self) -> tuple[str, ...]:
        return al.NAMES

    def joint_limits(self) -> JointLimits:
        return JointLimits.default()

    @abstractmethod
    def camera_names(self) -> tuple[str, ...]: ...

    @property
    def control_dt(self) -> float:
        return al.CONTROL_DT

    # ---- I/O
    @abstractmethod
    def read_state(self) -> RobotState:
        """Current joint state (cheap; called every control tick)."""

    @abstractmethod
    def read_cameras(self) -> dict[str, np.ndarray]:
        """Latest frame of every camera, RGB uint8 (may be slower than a tick: call it off the control thread)."""

    @abstractmethod
    def _send(self, q_target: np.ndarray) -> np.ndarray:
        """Backend-specific send of an already-validated target; returns what the hardware accepted."""

    def send_joint_target(self, q_target: np.ndarray) -> np.ndarray:
        """Send a 24-vector joint target; returns what was really sent (after clipping to the joint limits).

        Raises ValueError for a wrong shape or non-finite values (nothing is sent then).
        """
        if not self.is_connected:
            raise RuntimeError(f"{type(self).__name__} {self.robot_id}: send_joint_target before connect()")
        q = np.asarray(q_target, dtype=np.float64)
        if q.shape != (al.ACTION_DIM,):
            raise ValueError(f"q_target must have shape ({al.ACTION_DIM},), got {q.shape}")
        if not np.isfinite(q).all():
            raise ValueError(f"q_target has non-finite values at {np.flatnonzero(~np.isfinite(q)).tolist()}")
        return self._send(self.joint_limits().clip(q))

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()


class EpisodicRobot(RobotInterface):
    """A ``RobotInterface`` with episodes: a task scene that a reset re-randomises and that scores progress.

    A subclass rather than a mixin, so ``isinstance(robot, EpisodicRobot)`` also guarantees the whole HAL; the
    runtime checks it instead of probing for methods. ``reset`` and ``task_status`` are called on the control
    thread between two ticks; their replies must be plain data (the runtime converts numpy values).
    """

    @abstractmethod
    def reset(self, task: str | None = None, seed: int | None = None) -> dict:
        """Start a new episode (switching to ``task`` and re-seeding the scene when given); the episode info."""

    @abstractmethod
    def task_status(self) -> dict:
        """Progress of the current episode: at least ``score`` and ``success``."""

    def task_diagnostics(self) -> dict:
        """What the scoring reads, as numbers (how far an object is from its target, whether it is held): why an
        episode failed. Not per tick: the episode API's status reply and evaluation records carry it."""
        return {}

    @property
    @abstractmethod
    def instruction(self) -> str:
        """The language instruction of the current task (carried on every observation)."""
