"""Zenoh adapter over a PolicyHost: observations in on ``{prefix}/robot/*/obs`` (latest-only, one slot per robot),
chunks out on ``{prefix}/robot/{id}/chunk`` carrying ``obs_seq`` / ``obs_stamp_ns`` of the observation they answer.

Cadence per robot: ``asap`` infers on the newest observation as soon as the previous inference is done (stale
ones are overwritten, never queued); ``every_k`` infers when ``obs.step`` has advanced by at least k since the
last chunk (or went backwards: a reset). Robots are served oldest-waiting first, so with several robots on one
process none starves; a bad observation from one robot is dropped and counted, the others are unaffected.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import zenoh

from shared.bus import LatestSubscriber, Publisher
from shared.kit import RateLimitedLog
from shared.keys import Keys
from shared.messages import ActionChunk, Observation
from services.inference.host import PolicyHost
from services.inference.policy import ObservationError
from services.inference.settings import InferenceSettings

log = logging.getLogger("ew2d.inference.zenoh")


@dataclass
class RobotSlot:
    robot_id: str
    publisher: Publisher
    lock: threading.Lock = field(default_factory=threading.Lock)
    last_step: int | None = None
    chunks: int = 0
    skipped: int = 0
    errors: int = 0
    last_error: str = ""


class ZenohNode:
    def __init__(self, session: zenoh.Session, keys: Keys, host: PolicyHost, settings: InferenceSettings):
        self.session, self.keys, self.host, self.settings = session, keys, host, settings
        self.robots: dict[str, RobotSlot] = {}
        self._robots_lock = threading.Lock()
        self._stop = threading.Event()
        self.latest = LatestSubscriber(session, keys.robot_obs("*"), Observation)
        self._log_bad, self._log_failed = RateLimitedLog(log), RateLimitedLog(log)
        host.metrics.zenoh_rejected.set_function(lambda: self.latest.stats.rejected)
        self._threads = [threading.Thread(target=self._loop, name=f"infer-zenoh-{i}", daemon=True)
                         for i in range(settings.workers)]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ bookkeeping
    def _slot(self, robot_id: str) -> RobotSlot:
        with self._robots_lock:
            slot = self.robots.get(robot_id)
            if slot is None:
                pub = Publisher(self.session, self.keys.robot_chunk(robot_id), ActionChunk, express=True)
                slot = self.robots[robot_id] = RobotSlot(robot_id, pub)
                self.host.metrics.robots.set(len(self.robots))
                log.info("serving robot %s", robot_id)
            return slot

    def stats(self) -> dict:
        with self._robots_lock:
            robots = {r: {"chunks": s.chunks, "skipped": s.skipped, "errors": s.errors, "last_error": s.last_error}
                      for r, s in self.robots.items()}
        return {"robots": robots, "subscriber": self.latest.stats.as_dict(), "overwritten": self.latest.overwritten}

    def _skip_reason(self, slot: RobotSlot, obs: Observation) -> str | None:
        s = self.settings
        if obs.mode not in s.serve_modes:
            return "mode"
        if s.max_obs_age_s > 0 and (time.time_ns() - obs.header.stamp_ns) / 1e9 > s.max_obs_age_s:
            return "age"
        if s.cadence == "every_k" and slot.last_step is not None and 0 <= obs.step - slot.last_step < s.every_k:
            return "cadence"
        return None

    # ------------------------------------------------------------------ the worker
    def _loop(self) -> None:
        while not self._stop.is_set():
            item = self.latest.take(timeout=0.2)
            if item is None:
                continue
            obs, key = item
            try:
                self._serve(obs, key)
            except Exception as e:  # never let one message kill the worker
                self._log_failed(logging.ERROR, "zenoh worker failed on %s: %r", key, e, exc_info=True)

    def _serve(self, obs: Observation, key: str) -> None:
        arrived = self.latest.peek(key)
        t_arrival = arrived[1] if arrived is not None else time.monotonic()
        robot_id = self.keys.robot_id_of(key)
        slot = self._slot(robot_id)
        with slot.lock:
            if obs.robot_id != robot_id:
                slot.errors += 1
                slot.last_error = f"robot_id: {obs.robot_id!r} published on {key}"
                self.host.bad_input("zenoh")
                return
            reason = self._skip_reason(slot, obs)
            if reason is not None:
                slot.skipped += 1
                self.host.metrics.skipped.labels(reason).inc()
                return
            try:
                chunk, _ = self.host.act(obs, "zenoh")
            except ObservationError as e:
                slot.errors += 1
                slot.last_error = str(e)
                self._log_bad(logging.WARNING, "robot %s: bad observation: %s", robot_id, e)
                return
            except Exception as e:
                slot.errors += 1
                slot.last_error = f"{type(e).__name__}: {e}"
                self._log_failed(logging.ERROR, "robot %s: inference failed", robot_id, exc_info=True)
                return
            slot.chunks += 1
            slot.last_step = obs.step
            chunk = chunk.model_copy(update={"header": ActionChunk.header_for(
                seq=slot.chunks, source=f"inference/{self.host.instance}")})
            slot.publisher.put(chunk)
        self.host.finished("zenoh", time.monotonic() - t_arrival, obs.header.stamp_ns)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5)
        self.latest.close()
        with self._robots_lock:
            for slot in self.robots.values():
                slot.publisher.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
