"""Off-thread camera grabbing: renders (or reads) every camera at its own rate and keeps only the latest frames,
so the control tick never waits for rendering."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from robot_runtime.scheduler import DeadlineScheduler, TickStats
from shared.hal import RobotInterface
from shared.kit import RateLimitedLog

log = logging.getLogger("ew2d.robot_runtime.frames")


class FrameGrabber:
    """``with FrameGrabber(robot, hz) as g: g.latest()`` -> ({camera: RGB uint8}, monotonic stamp)."""

    def __init__(self, robot: RobotInterface, hz: float):
        self.robot, self.hz = robot, hz
        self._lock = threading.Lock()
        self._frames: dict[str, np.ndarray] = {}
        self._stamp = 0.0
        self._epoch = 0  # bumped by invalidate(): a render begun before it is thrown away
        self._stop = threading.Event()
        self._log_error = RateLimitedLog(log)
        self.stats = TickStats(keep=10_000)
        self._thread: threading.Thread | None = None

    def grab_once(self) -> None:
        with self._lock:
            epoch = self._epoch
        try:
            frames = self.robot.read_cameras()
        except Exception as e:  # a renderer hiccup must not kill the grabber
            self._log_error(logging.WARNING, "read_cameras failed: %r", e)
            return
        with self._lock:
            if epoch == self._epoch:  # else the scene was reset while rendering: these frames show the old one
                self._frames, self._stamp = frames, time.monotonic()

    def invalidate(self) -> None:
        """Forget the frames (the scene changed, e.g. an episode reset): ``latest()`` is empty until a render that
        began after this call finishes."""
        with self._lock:
            self._epoch += 1
            self._frames, self._stamp = {}, 0.0

    @property
    def errors(self) -> int:
        """``read_cameras`` failures so far."""
        return self._log_error.count

    def latest(self) -> tuple[dict[str, np.ndarray], float]:
        with self._lock:
            return self._frames, self._stamp

    def start(self) -> "FrameGrabber":
        if self.hz > 0 and self._thread is None:
            sched = DeadlineScheduler(1.0 / self.hz, self.grab_once, self._stop, stats=self.stats)
            self._thread = threading.Thread(target=sched.run, name="frame-grabber", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
