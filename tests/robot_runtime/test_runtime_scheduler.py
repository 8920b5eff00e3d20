"""Deadline scheduler on a simulated clock: ticks stay on the t0 + k * period grid (no sleep drift), an overrun is
not made up with a burst (missed deadlines are skipped and counted); the frame grabber keeps only the latest."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from robot_runtime import DeadlineScheduler
from robot_runtime.frames import FrameGrabber
from tests.fakes import FakeRobot


class SimClock:
    """Monotonic clock where sleep() oversleeps by a fixed error and work advances time."""

    def __init__(self, oversleep: float = 0.0007):
        self.t, self.oversleep = 50.0, oversleep

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s + self.oversleep


def test_no_drift_despite_sleep_error():
    clock, period = SimClock(), 1 / 30
    starts = []
    sched = DeadlineScheduler(period, lambda: (starts.append(clock.t), setattr(clock, "t", clock.t + 0.004)),
                              clock=clock, sleep=clock.sleep)
    sched.run(max_ticks=300)
    late = np.array(starts) - (starts[0] + period * np.arange(300))
    # each tick is late by the sleep error only: it never accumulates (sleep(dt) would drift 300 * 4.7 ms)
    assert np.all(late >= -1e-9) and np.max(late) == pytest.approx(0.0007, abs=1e-9)
    assert sched.stats.missed == 0


def test_overrun_skips_missed_deadlines_instead_of_bursting():
    clock, period = SimClock(oversleep=0.0), 0.1
    starts = []

    def work():
        starts.append(clock.t)
        clock.t += 0.35 if len(starts) == 3 else 0.01  # tick 3 overruns by 2.5 periods

    sched = DeadlineScheduler(period, work, clock=clock, sleep=clock.sleep)
    sched.run(max_ticks=6)
    rel = np.round((np.array(starts) - starts[0]) / period, 6)
    # it ends at 5.5 periods: deadlines 3 and 4 are skipped, 5 runs at once (late), then back on the grid
    assert list(rel) == [0, 1, 2, 5.5, 6, 7]
    assert sched.stats.missed == 2


def test_stop_event_ends_the_loop():
    stop = threading.Event()
    n = []
    sched = DeadlineScheduler(0.001, lambda: (n.append(1), len(n) >= 5 and stop.set()), stop)
    sched.run()
    assert len(n) == 5


def test_frame_grabber_serves_latest_frames_and_survives_errors():
    robot = FakeRobot(cameras=("top", "wrist_left"))
    robot.connect()
    g = FrameGrabber(robot, hz=200.0)
    g.grab_once()
    frames, stamp = g.latest()
    assert set(frames) == {"top", "wrist_left"} and stamp > 0
    robot.read_cameras = lambda: (_ for _ in ()).throw(RuntimeError("GL context lost"))
    g.grab_once()
    assert g.errors == 1 and g.latest()[0] is frames  # kept the last good frames
