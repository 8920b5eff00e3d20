"""The teleop control loop on a zenoh session (thin adapter around ``session.TakeoverSession``).

At the robot's rate (30 Hz, on a deadline grid): the robot's newest Observation (latest-only) -> its executed
command and mode into the session; the input source's packets -> ``TakeoverSession.step`` -> the command on
``cmd/teleop`` (JointCommand) and the takeover events (TakeoverEvent) on ``takeover``, the command first, so a
request always finds its preview at the robot. The robot's decisions (engaged / rejected / released) come in on
the same takeover key; what this node published itself (``header.source`` ``teleop/<operator>``) is skipped.

    with TeleopNode(session, keys, takeover, settings, make_source, state) as node:
        node.run(stop)               # until ``stop`` is set; a held robot is released on the way out

``make_source()`` is called once the robot has published its first observation when ``start_with_robot`` (the
synthetic operator replays its episode from the robot's start), else at once.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

import zenoh

from services.teleop.session import HELD, ServiceState, TakeoverSession
from services.teleop.sources import InputSource
from shared.bus import LatestSubscriber, Publisher, Subscriber
from shared.keys import Keys
from shared.kit import RateLimitedLog
from shared.messages import JointCommand, Observation, TakeoverEvent

log = logging.getLogger("ew2d.teleop")


class TeleopNode:
    def __init__(self, session: zenoh.Session, keys: Keys, takeover: TakeoverSession, *, robot_id: str,
                 control_dt: float, make_source: Callable[[], InputSource], state: ServiceState,
                 start_with_robot: bool = False, recorder=None):
        self.takeover, self.robot_id, self.dt, self.state = takeover, robot_id, control_dt, state
        self.operator_id = takeover.config.operator_id
        self.src = f"teleop/{self.operator_id}"
        self.make_source, self.source = make_source, None if start_with_robot else make_source()
        self.recorder = recorder
        self.counters = {"ticks": 0, "overruns": 0, "commands_sent": 0, "events_sent": 0, "observations": 0,
                         "tick_errors": 0}
        self._seq = {"cmd": 0, "event": 0}
        self._log_reject, self._log_tick = RateLimitedLog(log), RateLimitedLog(log)
        self.obs = LatestSubscriber(session, keys.robot_obs(robot_id), Observation)
        self.cmd_pub = Publisher(session, keys.robot_teleop_cmd(robot_id), JointCommand, express=True)
        self.event_pub = Publisher(session, keys.robot_takeover(robot_id), TakeoverEvent, drop_when_congested=False)
        self.events = Subscriber(session, keys.robot_takeover(robot_id), TakeoverEvent, self._on_event)
        self._latest: Observation | None = None

    def _on_event(self, msg: TakeoverEvent, key: str) -> None:
        if msg.header.source == self.src or msg.operator_id != self.operator_id:
            return
        if msg.kind == "rejected":
            self._log_reject(logging.WARNING, "takeover of %s rejected: %s", self.robot_id, msg.reason)
        elif msg.kind in ("engaged", "released"):
            log.info("takeover of %s: %s%s", self.robot_id, msg.kind, f" ({msg.reason})" if msg.reason else "")
        self.takeover.on_event(msg.kind, msg.operator_id, msg.reason)

    def tick(self) -> None:
        got = self.obs.take(timeout=0.0)
        if got is not None:
            self._latest = got[0]
            self.counters["observations"] += 1
            self.takeover.on_observation(self._latest.last_command, self._latest.mode)
        if self.source is None and self._latest is not None:
            self.source = self.make_source()
            log.info("input source %s started with robot %s", self.source.name, self.robot_id)
        before = self.takeover.phase
        out = self.takeover.step(self.source.poll() if self.source is not None else [])
        if out.command is not None:
            self._seq["cmd"] += 1
            self.cmd_pub.put(JointCommand.create(seq=self._seq["cmd"], source=self.src, robot_id=self.robot_id,
                                                 q_target=out.command))
            self.counters["commands_sent"] += 1
        for kind, reason in out.events:
            self._send_event(kind, reason)
        d = self.takeover.decision
        if d is not None and d.changed and d.state in ("live", "hold", "released"):
            log.info("input %s (last tracked %.0f ms ago)", d.state, d.age_s * 1e3)
        if self.takeover.phase != before:
            log.info("takeover phase %s -> %s%s", before, self.takeover.phase,
                     f" ({self.takeover.last_reason})" if self.takeover.last_reason else "")
        self.counters["ticks"] += 1
        self.state.update(self.snapshot())
        if self.recorder is not None:  # after the snapshot: committing an episode takes a while (fsync)
            self._record(before, out.command)

    def _record(self, before: str, command) -> None:
        """DAgger: one intervention episode per engagement (observation, executed command, raw operator packet)."""
        now = self.takeover.phase
        if now == "engaged" and before != "engaged" and self._latest is not None:
            self.recorder.begin(self.robot_id, self.operator_id, self._latest.instruction, "")
        elif before == "engaged" and now != "engaged":
            index = self.recorder.end(None, reason=self.takeover.last_reason or "released")
            log.info("DAgger episode %s recorded", index)
        if now == "engaged" and command is not None and self._latest is not None:
            self.recorder.add(self._latest, command, self.takeover.hygiene.gate.packet)

    def _send_event(self, kind: str, reason: str = "") -> None:
        self._seq["event"] += 1
        self.event_pub.put(TakeoverEvent.create(seq=self._seq["event"], source=self.src, robot_id=self.robot_id,
                                                kind=kind, reason=reason, operator_id=self.operator_id))
        self.counters["events_sent"] += 1
        log.info("sent takeover %s for robot %s%s", kind, self.robot_id, f" ({reason})" if reason else "")

    def snapshot(self) -> dict:
        return {"takeover": self.takeover.stats(), "hygiene": self.takeover.hygiene.stats(),
                "input": self.source.stats() if self.source is not None else {"started": False},
                "counters": dict(self.counters)}

    def run(self, stop: threading.Event) -> None:
        """Tick on a deadline grid (a late tick is not made up with a burst) until ``stop``."""
        self.state.loop = "running"
        next_t = time.monotonic()
        while not stop.is_set():
            try:
                self.tick()
            except Exception as e:  # the loop must survive anything; counted and logged rate-limited
                self.counters["tick_errors"] += 1
                self._log_tick(logging.ERROR, "teleop tick failed: %r", e, exc_info=True)
            next_t += self.dt
            delay = next_t - time.monotonic()
            if delay < 0:
                self.counters["overruns"] += 1
                next_t = time.monotonic()
            else:
                stop.wait(delay)
        if self.takeover.phase in HELD:  # a clean stop hands the robot back at once (a crash: the watchdog)
            self._send_event("released", "teleop stopping")
        if self.recorder is not None and self.recorder.recording:
            self.recorder.end(None, reason="teleop stopping")
        self.state.loop = "stopped"

    def close(self) -> None:
        for part in (self.events, self.obs, self.cmd_pub, self.event_pub):
            part.close()
        if self.source is not None:
            self.source.close()

    def __enter__(self) -> "TeleopNode":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
