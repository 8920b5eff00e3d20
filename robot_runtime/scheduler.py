"""Deadline-based periodic scheduler: tick k starts at t0 + k * period on the monotonic clock, so sleep error
does not accumulate (no ``sleep(dt)`` drift). A tick that overruns is not made up with a burst: missed deadlines
are skipped and counted, and the schedule stays on the original grid."""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

log = logging.getLogger("ew2d.robot_runtime.scheduler")


def use_realtime_priority(priority: int) -> bool:
    """Put the calling thread under SCHED_FIFO at ``priority`` (Linux; needs CAP_SYS_NICE). False if refused.

    The control thread sleeps most of each period, so a real-time class costs the rest of the machine little and
    removes the wake-up latency other busy processes would add to every tick.
    """
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (AttributeError, OSError) as e:
        log.warning("real-time priority %d refused (%s): running under the normal scheduler", priority, e)
        return False


@dataclass
class TickStats:
    """Start-time lateness (jitter) and duration of every tick, kept for the last ``keep`` ticks."""

    keep: int = 100_000
    late_s: list[float] = field(default_factory=list)
    work_s: list[float] = field(default_factory=list)
    starts: list[float] = field(default_factory=list)
    missed: int = 0  # deadlines skipped because a tick overran

    def add(self, start: float, late: float, work: float) -> None:
        for lst, v in ((self.starts, start), (self.late_s, late), (self.work_s, work)):
            lst.append(v)
            if len(lst) > self.keep:
                del lst[: len(lst) - self.keep]

    def summary(self) -> dict[str, float]:
        if len(self.starts) < 2:
            return {"ticks": len(self.starts), "missed": self.missed}
        late = np.asarray(self.late_s) * 1e3
        work = np.asarray(self.work_s) * 1e3
        span = self.starts[-1] - self.starts[0]
        return {
            "ticks": len(self.starts),
            "rate_hz": (len(self.starts) - 1) / span if span > 0 else float("nan"),
            "jitter_p50_ms": float(np.percentile(late, 50)),
            "jitter_p99_ms": float(np.percentile(late, 99)),
            "jitter_max_ms": float(late.max()),
            "work_p50_ms": float(np.percentile(work, 50)),
            "work_p99_ms": float(np.percentile(work, 99)),
            "missed": self.missed,
        }


class DeadlineScheduler:
    """Calls ``fn()`` every ``period`` seconds until ``stop`` is set (run it on its own thread or the main one)."""

    def __init__(self, period: float, fn: Callable[[], object], stop: threading.Event | None = None,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 stats: TickStats | None = None, realtime_priority: int = 0):
        if period <= 0:
            raise ValueError(f"period must be positive, got {period}")
        self.period, self.fn = period, fn
        self.stop = stop or threading.Event()
        self.clock, self.sleep = clock, sleep
        self.stats = stats or TickStats()
        self.realtime_priority = realtime_priority
        self.realtime = False

    def run(self, max_ticks: int | None = None) -> TickStats:
        """Tick until ``stop`` (or ``max_ticks``); a real-time priority, if asked for, applies to this thread."""
        self.realtime = use_realtime_priority(self.realtime_priority)
        t0 = self.clock()
        k = 0
        n = 0
        while not self.stop.is_set() and (max_ticks is None or n < max_ticks):
            deadline = t0 + k * self.period
            now = self.clock()
            if now < deadline:
                self.sleep(deadline - now)
                now = self.clock()
            start = now
            self.fn()
            end = self.clock()
            self.stats.add(start, start - deadline, end - start)
            n += 1
            k += 1
            # overran past the next deadline(s): skip them (stay on the grid) instead of bursting
            behind = int((end - (t0 + k * self.period)) // self.period)
            if behind > 0:
                self.stats.missed += behind
                k += behind
        return self.stats
