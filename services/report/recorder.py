"""What the run report needs from the bus: every robot's observations, chunks, status and takeover events.

``LoopRecorder(session, keys)`` subscribes (open it before the services start, so it sees every chunk: see
``latency``); observations feed the latency tracker and a ``FrameSampler`` (a camera frame now and then over the
whole run); takeover events and mode changes are kept with their times.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from services.report.latency import LatencyTracker
from shared.bus import Subscriber
from shared.keys import Keys
from shared.messages import ActionChunk, Observation, RobotStatus, TakeoverEvent


class FrameSampler:
    """Keeps at most ``keep`` frames spread over the run: one every ``period_s``; when full, every other one is
    dropped and the period doubles, so the frames stay evenly spaced whatever the run's length."""

    def __init__(self, keep: int = 32, period_s: float = 1.0, camera: str = "top"):
        if keep < 2 or period_s <= 0:
            raise ValueError(f"keep: must be >= 2 and period_s > 0, got {keep}, {period_s}")
        self.keep, self.period_s, self.camera = keep, period_s, camera
        self.frames: list[dict] = []  # {"t": s since start, "image", "camera", "robot", "step", "mode"}
        self._last = -np.inf

    def offer(self, obs: Observation, t: float) -> None:
        if t - self._last < self.period_s or not obs.images:
            return
        camera = self.camera if self.camera in obs.images else next(iter(obs.images))
        self.frames.append({"t": t, "image": np.array(obs.images[camera]), "camera": camera,
                            "robot": obs.robot_id, "step": obs.step, "mode": obs.mode})
        self._last = t
        if len(self.frames) >= self.keep:
            self.frames, self.period_s = self.frames[::2], self.period_s * 2
            self._last = self.frames[-1]["t"]

    def strip(self, n: int = 8) -> list[dict]:
        """``n`` frames evenly spaced over those kept (all when fewer)."""
        if len(self.frames) <= n:
            return list(self.frames)
        return [self.frames[int(i)] for i in np.linspace(0, len(self.frames) - 1, n).round()]


class LoopRecorder:
    def __init__(self, session, keys: Keys, robot_id: str = "*"):
        self.t0 = time.monotonic()
        self.latency, self.frames = LatencyTracker(), FrameSampler()
        self.takeover_events: list[dict] = []
        self.modes: list[dict] = []  # {"t", "robot", "mode"} at every change
        self.last_status: dict[str, RobotStatus] = {}
        self._lock = threading.Lock()
        self._subs = [Subscriber(session, keys.robot_obs(robot_id), Observation, self._obs),
                      Subscriber(session, keys.robot_chunk(robot_id), ActionChunk,
                                 lambda m, k: self.latency.on_chunk(m)),
                      Subscriber(session, keys.robot_status(robot_id), RobotStatus, self._status),
                      Subscriber(session, keys.robot_takeover(robot_id), TakeoverEvent, self._takeover)]

    def now(self) -> float:
        return time.monotonic() - self.t0

    def _obs(self, obs: Observation, key: str) -> None:
        self.latency.on_obs(obs)
        with self._lock:
            self.frames.offer(obs, self.now())

    def _status(self, status: RobotStatus, key: str) -> None:
        self.latency.on_status(status)
        with self._lock:
            prev = self.last_status.get(status.robot_id)
            if prev is None or prev.mode != status.mode:
                self.modes.append({"t": round(self.now(), 2), "robot": status.robot_id, "mode": status.mode})
            self.last_status[status.robot_id] = status

    def _takeover(self, ev: TakeoverEvent, key: str) -> None:
        with self._lock:
            self.takeover_events.append({"t": round(self.now(), 2), "robot": ev.robot_id, "kind": ev.kind,
                                         "source": ev.header.source, "operator": ev.operator_id,
                                         "reason": ev.reason})

    def rejected_samples(self) -> int:
        """Samples the subscribers dropped as invalid (counted by the bus helpers)."""
        return sum(s.stats.rejected for s in self._subs)

    def close(self) -> None:
        for s in self._subs:
            s.close()
