"""Typed publishers and subscribers over zenoh.

Subscribers decode and validate every sample on zenoh's callback thread. A sample that fails validation is
dropped, counted and logged (rate-limited) with the field that failed; it never raises into the service. An
exception in the user's callback is counted and logged the same way.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Generic, TypeVar

import zenoh

from shared import codec
from shared.errors import DecodeError
from shared.kit import RateLimitedLog
from shared.messages import Message

M = TypeVar("M", bound=Message)
log = logging.getLogger("ew2d.bus")


class Publisher(Generic[M]):
    """Publishes messages of one type on one key."""

    def __init__(self, session: zenoh.Session, key: str, msg_type: type[M], *, image_format: str = "jpeg",
                 jpeg_quality: int = 90, drop_when_congested: bool = True, express: bool = False):
        self.key, self.msg_type = key, msg_type
        self.image_format, self.jpeg_quality = image_format, jpeg_quality
        cc = zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
        self._pub = session.declare_publisher(key, congestion_control=cc, express=express)
        self.sent = 0

    def put(self, msg: M) -> int:
        """Encode and publish; returns the payload size in bytes."""
        if not isinstance(msg, self.msg_type):
            raise TypeError(f"publisher on {self.key} sends {self.msg_type.__name__}, got {type(msg).__name__}")
        data = codec.encode(msg, self.image_format, self.jpeg_quality)
        self._pub.put(data)
        self.sent += 1
        return len(data)

    def close(self) -> None:
        self._pub.undeclare()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class SubscriberStats:
    received: int = 0  # valid messages delivered
    rejected: int = 0  # samples that failed decoding/validation (dropped)
    callback_errors: int = 0  # exceptions raised by the user's callback
    last_error: str = ""
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def as_dict(self) -> dict[str, int | str]:
        return {"received": self.received, "rejected": self.rejected, "callback_errors": self.callback_errors,
                "last_error": self.last_error}


class Subscriber(Generic[M]):
    """Calls ``callback(msg, key)`` for each valid message of ``msg_type`` on ``key`` (wildcards allowed)."""

    def __init__(self, session: zenoh.Session, key: str, msg_type: type[M], callback: Callable[[M, str], None],
                 *, limits: codec.Limits = codec.DEFAULT_LIMITS):
        self.key, self.msg_type, self.limits = key, msg_type, limits
        self.stats = SubscriberStats()
        self._callback = callback
        self._log_bad, self._log_cb = RateLimitedLog(log), RateLimitedLog(log)
        self._exact = "*" not in key and "$" not in key  # every sample's key is ours: no need to read it
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = self.key if self._exact else str(sample.key_expr)
        try:
            msg = codec.decode(sample.payload.to_bytes(), self.msg_type, self.limits)
        except Exception as e:  # noqa: BLE001 -- a bad sample (or a decoder bug) must not kill the subscriber
            self._count_failure("rejected", f"{key}: {e}" if isinstance(e, DecodeError)
                                else f"{key}: {type(e).__name__}: {e}")
            if isinstance(e, DecodeError):
                self._log_bad(logging.WARNING, "dropped bad %s on %s: %s", self.msg_type.__name__, key, e)
            else:
                self._log_bad(logging.ERROR, "decoder failure on %s: %r", key, e)
            return
        self.stats.received += 1  # only this subscriber's callback thread writes it
        try:
            self._callback(msg, key)
        except Exception as e:  # noqa: BLE001
            self._count_failure("callback_errors", f"{key}: callback {type(e).__name__}: {e}")
            self._log_cb(logging.ERROR, "callback for %s raised: %r", key, e)

    def _count_failure(self, counter: str, error: str) -> None:
        with self.stats._lock:
            setattr(self.stats, counter, getattr(self.stats, counter) + 1)
            self.stats.last_error = error

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LatestSubscriber(Generic[M]):
    """Latest-only subscription for control streams: keeps one slot per concrete key, never a backlog.

    ``take()`` returns the newest message not taken yet (waiting up to ``timeout``), so a slow consumer skips stale
    ones instead of working through them. With a wildcard key each concrete key (robot) has its own slot:
    ``take(key=...)`` reads one; ``take()`` serves the slot that has waited longest, so no robot starves.
    """

    def __init__(self, session: zenoh.Session, key: str, msg_type: type[M], *,
                 on_new: Callable[[str], None] | None = None, limits: codec.Limits = codec.DEFAULT_LIMITS):
        self._cv = threading.Condition()
        self._slots: dict[str, tuple[M, float]] = {}
        self._fresh: set[str] = set()
        self.overwritten = 0  # messages replaced before anyone took them
        self._on_new = on_new
        self._sub = Subscriber(session, key, msg_type, self._store, limits=limits)
        self.key, self.stats = key, self._sub.stats

    def _store(self, msg: M, key: str) -> None:
        with self._cv:
            if key in self._fresh:
                self.overwritten += 1
            self._slots[key] = (msg, time.monotonic())
            self._fresh.add(key)
            self._cv.notify_all()
        if self._on_new is not None:
            self._on_new(key)

    def take(self, key: str | None = None, timeout: float | None = 0.0) -> tuple[M, str] | None:
        """The newest untaken message (of ``key``, or of any key), or None after ``timeout`` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while True:
                ready = [k for k in self._fresh if key is None or k == key]
                if ready:
                    k = min(ready, key=lambda k: self._slots[k][1]) if key is None else ready[0]
                    self._fresh.discard(k)
                    return self._slots[k][0], k
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cv.wait(remaining)

    def peek(self, key: str) -> tuple[M, float] | None:
        """The newest message of ``key`` and its arrival time (monotonic), taken or not."""
        with self._cv:
            return self._slots.get(key)

    def keys(self) -> list[str]:
        with self._cv:
            return list(self._slots)

    def close(self) -> None:
        self._sub.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
