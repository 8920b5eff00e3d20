"""The Zenoh operator-input source: ``OperatorInput`` on ``{prefix}/teleop/{operator}/input`` -> packets.

A thin adapter: ``shared.bus.Subscriber`` decodes and validates each sample on zenoh's callback thread (a bad
sample is dropped, counted in ``bus_rejected`` and logged rate-limited by the bus, with the field named); a valid
message becomes an ``OperatorPacket`` stamped with the arrival time of the queue's clock and is queued
(``sources.QueuedSource``: why queued, not latest-only, is in ``sources``). The sequence number and the device
time are ``header.seq`` and ``header.stamp_ns`` (the publisher stamps the sample time there).

    with open_session(settings) as session, ZenohSource(session, Keys(), "op1") as source:
        packets = source.poll(timeout=1 / 90)

``publish_packet`` is the other direction (a synthetic operator or a bridge relaying onto the bus).
"""

from __future__ import annotations

import time

import zenoh

from services.teleop.packet import OperatorPacket, packet_from_message
from services.teleop.sources import DEFAULT_CAPACITY, Clock, QueuedSource
from shared.bus import Publisher, Subscriber
from shared.errors import DecodeError
from shared.keys import Keys
from shared.messages import OperatorInput


class ZenohSource(QueuedSource):
    def __init__(self, session: zenoh.Session, keys: Keys, operator_id: str, *, capacity: int = DEFAULT_CAPACITY,
                 clock: Clock = time.monotonic_ns):
        if operator_id == "*":
            raise ValueError("operator_id: one operator per source (the hygiene judges one sequence), not '*'")
        super().__init__(f"zenoh:{operator_id}", capacity=capacity, clock=clock)
        self.operator_id = operator_id
        self.key = keys.teleop_input(operator_id)
        self._sub = Subscriber(session, self.key, OperatorInput, self._on_message)

    def _on_message(self, msg: OperatorInput, key: str) -> None:
        arrival = self.now_ns()
        if msg.operator_id != self.operator_id:
            self.reject("operator_id", f"operator_id: {msg.operator_id!r} published on {key}")
            return
        try:
            packet = packet_from_message(msg, arrival, "zenoh")
        except DecodeError as e:  # what the schema lets through and a packet does not (e.g. quaternion norm)
            self.reject("invalid", str(e))
            return
        self.put(packet)

    def stats(self) -> dict[str, int | str]:
        out = super().stats()
        bus = self._sub.stats.as_dict()
        out["bus_rejected"] = bus["rejected"]
        if bus["last_error"] and not out["last_error"]:
            out["last_error"] = bus["last_error"]
        return out

    def close(self) -> None:
        self._sub.close()


def publish_packet(publisher: Publisher[OperatorInput], packet: OperatorPacket) -> int:
    """Publish ``packet`` as an ``OperatorInput`` (header.seq = seq, header.stamp_ns = device time)."""
    return publisher.put(packet.to_message())
