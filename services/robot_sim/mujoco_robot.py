"""MuJoCo backend of the HAL (an ``EpisodicRobot``): lockstep 30 Hz control, PD servos (MIT PD law, paper eq. (18),
Appendix A), headless cameras, task episodes and scoring.

``send_joint_target(q24)`` sets the PD targets (arm joints in rad; hand channels in [0, 1] mapped onto the
Revo2 joint ranges, distal joints following through equality constraints) and advances physics by one control
period (control_dt / physics_dt substeps). ``read_cameras()`` may be called from any thread: it copies the
state under the lock and renders outside it on the renderer's own GL thread.
"""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np

from shared import action_layout as al
from shared.hal import EpisodicRobot, RobotState
from services.robot_sim.config import SimConfig
from services.robot_sim.model import names
from services.robot_sim.model.scene import build_model
from services.robot_sim.rendering import SceneRenderer, Snapshot
from services.robot_sim.tasks import make_task
from services.robot_sim.tasks.base import Progress

HAND_SCALE = np.array([v for g in al.GROUPS for v in ((1.0,) * 6 if g.kind == "arm" else al.HAND_JOINT_UPPER)])
SETTLE_S = 0.3  # physics run after a reset so objects come to rest before the first observation


def pd_torque(kp, kd, q_target, q, dq, limit=None) -> np.ndarray:
    """Paper eq. (18), Appendix A (MIT PD control): tau = Kp (q_hat - q) - Kd dq, clipped to +-limit if given."""
    tau = np.asarray(kp) * (np.asarray(q_target) - np.asarray(q)) - np.asarray(kd) * np.asarray(dq)
    return tau if limit is None else np.clip(tau, -np.asarray(limit), np.asarray(limit))


def to_joint_space(q24: np.ndarray) -> np.ndarray:
    """24-vector in the shared layout (hands normalised) -> the 24 actuated joint angles [rad]."""
    return np.asarray(q24, float) * HAND_SCALE


def from_joint_space(qj: np.ndarray) -> np.ndarray:
    return np.asarray(qj, float) / HAND_SCALE


class MujocoRobot(EpisodicRobot):
    """The bimanual Piper + Revo2 emulator. ``MujocoRobot(SimConfig(...))``; use with ``with``."""

    def __init__(self, config: SimConfig | None = None):
        self.config = config or SimConfig()
        self.robot_id = self.config.robot_id
        self._lock = threading.RLock()
        self._connected = False
        self._renderer: SceneRenderer | None = None
        self._task_name, self._seed = self.config.task, int(self.config.seed)
        self._build(self._task_name)
        self.reset(self._task_name, self._seed)

    # ---- model lifecycle
    def _build(self, task_name: str) -> None:
        task = make_task(task_name, self.config.objects)
        model = build_model(self.config, task)
        task.bind(model)
        old = self._renderer
        with self._lock:
            self.task, self.model, self.data = task, model, mujoco.MjData(model)
            self._renderer = None
            jids = [model.joint(j).id for j in names.actuated_joints()]
            self._qadr = model.jnt_qposadr[jids]
            self._dadr = model.jnt_dofadr[jids]
        if old is not None:
            old.close()

    def reset(self, task: str | None = None, seed: int | None = None) -> dict:
        """Re-randomise the scene by seed (and switch task if given); returns the episode info."""
        if task is not None and task != self._task_name:
            self._build(task)
            self._task_name = task
        if seed is not None:
            self._seed = int(seed)
        with self._lock:
            m, d = self.model, self.data
            mujoco.mj_resetData(m, d)
            qj = to_joint_space(al.REST)
            d.qpos[self._qadr] = qj
            d.ctrl[:] = qj
            self.task.randomize(m, d, np.random.default_rng(self._seed))
            mujoco.mj_forward(m, d)
            for _ in range(int(round(SETTLE_S / m.opt.timestep))):
                mujoco.mj_step(m, d)
            d.time = 0.0
            self._last = al.REST.copy()
            self._step = 0
            self.progress = Progress(self.task)
            self.progress.update(m, d, 0)
        return {"task": self._task_name, "seed": self._seed, "instruction": self.instruction,
                "subtasks": {s.name: s.points for s in self.task.subtasks}, "max_steps": self.task.max_steps}

    # ---- HAL
    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        self._connected = False
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def is_connected(self) -> bool:
        return self._connected

    def camera_names(self) -> tuple[str, ...]:
        return tuple(self.config.cameras)

    @property
    def control_dt(self) -> float:
        return self.config.control_dt

    def _send(self, q_target: np.ndarray) -> np.ndarray:
        q = np.asarray(q_target, float).copy()
        with self._lock:
            m, d = self.model, self.data
            d.ctrl[:] = to_joint_space(q)
            for _ in range(self.config.substeps):
                mujoco.mj_step(m, d)
            self._last = q
            self._step += 1
            self.progress.update(m, d, self._step)
        return q.copy()

    def read_state(self) -> RobotState:
        with self._lock:
            q = from_joint_space(self.data.qpos[self._qadr])
            dq = from_joint_space(self.data.qvel[self._dadr])
            last = self._last.copy()
        return RobotState(q=q, dq=dq, last_command=last, stamp_ns=time.time_ns())

    def read_cameras(self) -> dict[str, np.ndarray]:
        return self.render(self.camera_names())

    # ---- rendering (any thread)
    def _get_renderer(self) -> SceneRenderer:
        if not self.config.render:
            raise RuntimeError("rendering is disabled (SimConfig.render=False)")
        with self._lock:
            if self._renderer is None:
                self._renderer = SceneRenderer(self.model, self.config.image_hw, self.config.gl_backend)
            return self._renderer

    def snapshot(self) -> Snapshot:
        with self._lock:
            return Snapshot.of(self.data)

    def render(self, cameras=(), posed: dict | None = None, snap: Snapshot | None = None) -> dict[str, np.ndarray]:
        """Render model cameras and/or cameras moved to given poses {name: (camera, pos, mat)} of one state."""
        renderer = self._get_renderer()
        return renderer.render(snap or self.snapshot(), cameras, posed)

    # ---- task
    def task_status(self) -> dict:
        with self._lock:
            return {**self.progress.status(), "step": self._step, "seed": self._seed}

    def task_diagnostics(self) -> dict:
        with self._lock:
            return self.task.diagnostics(self.model, self.data)

    @property
    def instruction(self) -> str:
        return self.task.instruction

    @property
    def physics_time(self) -> float:
        with self._lock:
            return float(self.data.time)

    @property
    def lock(self) -> threading.RLock:
        """Held while physics steps; take it to read ``model``/``data`` consistently (privileged access)."""
        return self._lock
