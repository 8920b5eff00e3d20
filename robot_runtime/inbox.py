"""Thread-safe inbox between the bus callbacks and the control tick.

Control streams are latest-only: of the chunks (and of the teleop commands) that arrived since the last tick only
the newest is applied -- an older one would be blended in just to be replaced on the same tick. Takeover events
and episode requests are kept in order (each is a decision).
"""

from __future__ import annotations

import threading
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field

from shared.messages import ActionChunk, JointCommand, TakeoverEvent

MAX_QUEUED = 64  # events / episode requests waiting for one tick; beyond that the oldest are dropped


@dataclass
class Batch:
    chunk: ActionChunk | None = None
    teleop: tuple[JointCommand, float] | None = None
    events: list[TakeoverEvent] = field(default_factory=list)
    episode: list[tuple[dict, Future]] = field(default_factory=list)
    superseded: int = 0  # chunks / teleop commands replaced by a newer one before a tick took them


class Inbox:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._chunk: ActionChunk | None = None
        self._teleop: tuple[JointCommand, float] | None = None
        self._events: deque[TakeoverEvent] = deque(maxlen=MAX_QUEUED)
        self._episode: deque[tuple[dict, Future]] = deque()
        self._superseded = 0

    def put_chunk(self, chunk: ActionChunk, now: float) -> None:
        with self._lock:
            self._superseded += self._chunk is not None
            self._chunk = chunk

    def put_teleop(self, cmd: JointCommand, now: float) -> None:
        with self._lock:
            self._superseded += self._teleop is not None
            self._teleop = (cmd, now)

    def put_event(self, event: TakeoverEvent) -> None:
        with self._lock:
            self._events.append(event)

    def put_episode(self, request: dict) -> Future:
        fut: Future = Future()
        with self._lock:
            if len(self._episode) >= MAX_QUEUED:
                fut.set_exception(RuntimeError(f"too many episode requests queued ({MAX_QUEUED})"))
                return fut
            self._episode.append((request, fut))
        return fut

    def drain(self) -> Batch:
        with self._lock:
            b = Batch(self._chunk, self._teleop, list(self._events), list(self._episode), self._superseded)
            self._chunk, self._teleop, self._superseded = None, None, 0
            self._events.clear()
            self._episode.clear()
        return b
