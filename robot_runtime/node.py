"""Zenoh adapter of the robot runtime (thin: no control logic here), shared by every robot service.

Subscribes ``{prefix}/robot/{id}/chunk`` (ActionChunk), ``.../cmd/teleop`` (JointCommand) and ``.../takeover``
(TakeoverEvent) into the runtime's inbox; publishes ``.../obs`` (Observation, every control tick), ``.../status``
(RobotStatus) and the takeover decisions on ``.../takeover``; serves ``.../episode`` (reset / status); holds the
liveliness token ``{prefix}/alive/{service}/{id}`` (``robot_sim``, ``piper_driver``, ...). Encoding and
publishing run on their own thread (latest-only for observations), so the control tick never waits on the bus;
rendering (or camera reads) run on the frame-grabber thread.
"""

from __future__ import annotations

import logging
import sys
import threading
from collections import deque
from typing import Callable

import zenoh

from robot_runtime.config import RuntimeConfig
from robot_runtime.frames import FrameGrabber
from robot_runtime.runtime import RobotRuntime
from robot_runtime.scheduler import DeadlineScheduler, TickStats
from shared.bus import Publisher, Subscriber, declare_alive, serve
from shared.hal import RobotInterface
from shared.keys import Keys
from shared.kit import RateLimitedLog
from shared.messages import ActionChunk, JointCommand, Observation, RobotStatus, TakeoverEvent

log = logging.getLogger("ew2d.robot_runtime.node")


class BusSink:
    """The runtime's sink: hands messages to a publishing thread (observations and status latest-only, takeover
    decisions all kept, in order). ``on_status`` also sees each status, on the runtime's thread (keep it cheap)."""

    def __init__(self, session: zenoh.Session, keys: Keys, robot_id: str, image_format: str = "jpeg",
                 jpeg_quality: int = 90, on_status: Callable[[RobotStatus], None] | None = None):
        self._on_status = on_status
        self._obs_pub = Publisher(session, keys.robot_obs(robot_id), Observation, image_format=image_format,
                                  jpeg_quality=jpeg_quality)
        self._status_pub = Publisher(session, keys.robot_status(robot_id), RobotStatus)
        self._event_pub = Publisher(session, keys.robot_takeover(robot_id), TakeoverEvent, drop_when_congested=False)
        self._cv = threading.Condition()
        self._obs: Observation | None = None
        self._status: RobotStatus | None = None
        self._events: deque[TakeoverEvent] = deque(maxlen=256)
        self._closing = False
        self.dropped_obs = 0  # observations replaced before the thread could publish them
        self._log_error = RateLimitedLog(log)
        self._thread = threading.Thread(target=self._run, name="bus-sink", daemon=True)
        self._thread.start()

    def observation(self, msg: Observation) -> None:
        with self._cv:
            self.dropped_obs += self._obs is not None
            self._obs = msg
            self._cv.notify()

    def status(self, msg: RobotStatus) -> None:
        if self._on_status is not None:
            self._on_status(msg)
        with self._cv:
            self._status = msg
            self._cv.notify()

    def takeover(self, msg: TakeoverEvent) -> None:
        with self._cv:
            self._events.append(msg)
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not (self._closing or self._obs or self._status or self._events):
                    self._cv.wait()
                if self._closing and not (self._obs or self._status or self._events):
                    return
                events, self._events = list(self._events), deque(maxlen=256)
                status, obs, self._status, self._obs = self._status, self._obs, None, None
            for pub, msg in [*((self._event_pub, e) for e in events), (self._status_pub, status),
                             (self._obs_pub, obs)]:
                if msg is None:
                    continue
                try:
                    pub.put(msg)
                except Exception as e:  # a publish failure is logged, never fatal
                    self._log_error(logging.WARNING, "publish on %s failed: %r", pub.key, e)

    @property
    def errors(self) -> int:
        """Failed publishes so far."""
        return self._log_error.count

    def close(self) -> None:
        with self._cv:
            self._closing = True
            self._cv.notify()
        self._thread.join(5.0)
        for p in (self._obs_pub, self._status_pub, self._event_pub):
            p.close()


def run_node(robot: RobotInterface, session: zenoh.Session, keys: Keys, config: RuntimeConfig, *,
             camera_hz: float, stop: threading.Event, service: str | None = None, image_format: str = "jpeg",
             jpeg_quality: int = 90, episode_timeout_s: float = 30.0, realtime_priority: int = 0,
             gil_switch_interval_s: float = 0.0, on_ready: Callable[[], None] | None = None,
             on_status: Callable[[RobotStatus], None] | None = None) -> TickStats:
    """Run the robot runtime on the bus until ``stop`` is set; returns the control loop's tick statistics.

    ``service`` names the liveliness token ``alive/{service}/{robot_id}`` (``"robot_sim"``, ``"piper_driver"``);
    when None it is the service part of ``config.source`` (``"robot_sim/robot0"`` -> ``"robot_sim"``). The
    control loop runs on its own thread (under SCHED_FIFO when ``realtime_priority`` > 0 and permitted);
    ``gil_switch_interval_s`` > 0 shortens the interpreter's switch interval so the control thread waits less for
    the GIL held by the render / publish threads. ``on_status`` sees every RobotStatus the runtime publishes
    (a service's HTTP status route keeps the latest).
    """
    rid = config.robot_id
    service = service or config.source.split("/", 1)[0]
    if gil_switch_interval_s > 0:
        sys.setswitchinterval(gil_switch_interval_s)
    sink = BusSink(session, keys, rid, image_format, jpeg_quality, on_status=on_status)
    grabber = FrameGrabber(robot, camera_hz) if camera_hz > 0 and robot.camera_names() else None
    runtime = RobotRuntime(robot, config, sink, frames=(lambda: grabber.latest()[0]) if grabber else None,
                           on_reset=grabber.invalidate if grabber else None)
    sched = DeadlineScheduler(config.control_dt, runtime.safe_tick, stop, realtime_priority=realtime_priority)
    subs: list[Subscriber] = []
    runtime.extra_counters = lambda: {
        "missed_deadlines": sched.stats.missed, "obs_dropped_by_bus": sink.dropped_obs,
        "publish_errors": sink.errors, "bad_messages": sum(s.stats.rejected for s in subs),
        "frame_errors": grabber.errors if grabber else 0}

    def on_episode(req: dict) -> dict:
        fut = runtime.submit_episode(req)
        # exception() rather than result(): re-raising the control thread's exception here would chain this
        # frame (and zenoh's Query in the caller's frame) into its traceback, and a Query that stays alive is
        # never finalised, so the caller would see a timeout instead of the error reply
        exc = fut.exception(timeout=episode_timeout_s)
        if exc is not None:
            return {"error": f"{type(exc).__name__}: {exc}"}
        return fut.result()

    subs += [Subscriber(session, keys.robot_chunk(rid), ActionChunk, lambda m, k: runtime.submit_chunk(m)),
            Subscriber(session, keys.robot_teleop_cmd(rid), JointCommand, lambda m, k: runtime.submit_teleop(m)),
            Subscriber(session, keys.robot_takeover(rid), TakeoverEvent, lambda m, k: runtime.submit_takeover(m))]
    queryable = serve(session, keys.robot_episode(rid), on_episode)
    token = declare_alive(session, keys, service, rid)
    try:
        if grabber:
            grabber.start()
            for _ in range(200):  # the first observation should carry images: wait for the first frames
                if grabber.latest()[0] or stop.wait(0.05):
                    break
        log.info("%s robot %s: %.1f Hz control, cameras %s at %.1f Hz", service, rid, 1 / config.control_dt,
                 ",".join(robot.camera_names()) if grabber else "off", camera_hz if grabber else 0.0)
        control = threading.Thread(target=sched.run, name="control-loop", daemon=True)
        control.start()
        if on_ready:
            on_ready()
        while control.is_alive() and not stop.wait(0.2):
            pass
        stop.set()
        control.join(10.0)
        stats = sched.stats
    finally:
        token.undeclare()
        queryable.undeclare()
        for s in subs:
            s.close()
        if grabber:
            grabber.close()
        sink.close()
        rejected = sum(s.stats.rejected for s in subs)
        log.info("robot %s control loop ran %s real-time priority", rid, "with" if sched.realtime else "without")
        log.info("robot %s stopped after %d ticks (%d bad messages dropped, %d tick errors): %s", rid,
                 runtime.counters["ticks"], rejected, runtime.counters["tick_errors"], stats_summary(sched.stats))
    return stats


def stats_summary(stats: TickStats) -> str:
    s = stats.summary()
    return ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in s.items())
