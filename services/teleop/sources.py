"""Operator input sources behind one interface (transport-free; the transports are thin adapters around it).

    class InputSource:                        # like openpi's BasePolicy: tiny, swapped freely
        poll(timeout=0.0) -> list[OperatorPacket]   # every packet that arrived since the last poll, in arrival order
        latest(timeout=0.0) -> OperatorPacket | None  # only the newest of them
        stats() -> dict                        # counters (received, rejected per reason, overflowed, ...)
        close()                                # also ``with source:``

Implementations: ``ZenohSource`` (``zenoh_source.py``, OperatorInput on ``teleop_input(operator)``),
``QueuedSource`` fed by the websocket bridge (``bridge.py``: ``bridge_router(source, api_key)``) and
``SyntheticOperator`` (``synthetic.py``, a scripted expert replayed as a tracked person). The teleop loop takes any
of them: every control tick it offers ``poll()`` to ``InputHygiene`` and retargets what the hygiene hands back.

Queued, not latest-only, and why: the hygiene must see every packet to reject reordered and duplicated ones by
their sequence number, to count the gaps, and to estimate velocity for bridging; with a latest-by-arrival slot a
reordered old packet could overwrite a newer one unseen. The controller still never works through a backlog:
the queue is bounded (``capacity``, ~0.7 s at 90 Hz; the oldest are dropped and counted as ``overflowed``), stale
packets are rejected by age, and the IK runs once per tick on the newest good one.
"""

from __future__ import annotations

import collections
import threading
import time
from abc import ABC, abstractmethod
from typing import Callable, Protocol

from services.teleop.packet import OperatorPacket

Clock = Callable[[], int]  # nanoseconds; the arrival clock of a source and the hygiene's clock must be the same
DEFAULT_CAPACITY = 64


class InputSource(ABC):
    """Where operator packets come from. ``poll`` is called by one consumer thread."""

    name: str = "source"
    _skipped: int = 0  # packets ``latest`` passed over

    @abstractmethod
    def poll(self, timeout: float = 0.0) -> list[OperatorPacket]:
        """Every packet that arrived since the last call, oldest arrival first; waits up to ``timeout`` s for the
        first when there is none (0: do not wait)."""

    def latest(self, timeout: float = 0.0) -> OperatorPacket | None:
        """The newest packet that arrived since the last call (older ones are skipped, counted as ``skipped``)."""
        packets = self.poll(timeout)
        self._skipped += max(len(packets) - 1, 0)
        return packets[-1] if packets else None

    @abstractmethod
    def stats(self) -> dict[str, int | str]:
        """Counters of this source (plain data, for /healthz and logs)."""

    def close(self) -> None:
        """Release what the source holds (subscriptions, threads)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class PacketSink(Protocol):
    """What a transport adapter feeds: ``now_ns()`` stamps arrivals in the consumer's clock, ``put`` delivers a
    valid packet, ``reject`` counts one that could not be made a packet (``reason``, the text naming the field)."""

    def now_ns(self) -> int: ...

    def put(self, packet: OperatorPacket) -> None: ...

    def reject(self, reason: str, detail: str) -> None: ...


class QueuedSource(InputSource):
    """A bounded, thread-safe packet queue: an ``InputSource`` for the consumer and a ``PacketSink`` for the
    transports (zenoh callbacks, the websocket bridge's event loop)."""

    def __init__(self, name: str = "queue", *, capacity: int = DEFAULT_CAPACITY, clock: Clock = time.monotonic_ns):
        if capacity < 1:
            raise ValueError(f"capacity: must be >= 1, got {capacity}")
        self.name, self.capacity, self.clock = name, capacity, clock
        self._queue: collections.deque[OperatorPacket] = collections.deque()
        self._cv = threading.Condition()
        self._counts = collections.Counter()
        self._rejected = collections.Counter()
        self._last_error = ""

    # ---------------------------------------------------------------- sink side
    def now_ns(self) -> int:
        return self.clock()

    def put(self, packet: OperatorPacket) -> None:
        with self._cv:
            if len(self._queue) >= self.capacity:
                self._queue.popleft()
                self._counts["overflowed"] += 1
            self._queue.append(packet)
            self._counts["received"] += 1
            self._cv.notify_all()

    def reject(self, reason: str, detail: str) -> None:
        with self._cv:
            self._rejected[reason] += 1
            self._last_error = detail

    # ---------------------------------------------------------------- source side
    def poll(self, timeout: float = 0.0) -> list[OperatorPacket]:
        with self._cv:
            if not self._queue and timeout > 0:
                self._cv.wait_for(lambda: bool(self._queue), timeout)
            out = list(self._queue)
            self._queue.clear()
            self._counts["delivered"] += len(out)
            return out

    def stats(self) -> dict[str, int | str]:
        with self._cv:
            out: dict[str, int | str] = {k: self._counts[k] for k in ("received", "delivered", "overflowed")}
            out["rejected"] = sum(self._rejected.values())
            out.update({f"rejected_{k}": v for k, v in sorted(self._rejected.items())})
            out["skipped"] = self._skipped
            out["last_error"] = self._last_error
            return out
