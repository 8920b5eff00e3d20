"""The Zenoh operator-input source over real zenoh sessions (an embedded router, two client sessions): packets
carry header.seq / stamp_ns / source as seq / device time / stream and the arrival on the source's clock; bad
samples and foreign operator ids are counted, never delivered; the queue is bounded."""

from __future__ import annotations

import numpy as np
import pytest

from services.teleop.zenoh_source import ZenohSource, publish_packet
from shared.bus import Publisher
from shared.keys import Keys
from shared.messages import HandInput, OperatorInput
from tests.conftest import eventually
from tests.teleop.helpers import MS, T0, packet, side

KEYS = Keys()


def routed(pub: Publisher, source: ZenohSource) -> int:
    """Publish warm-up packets until the source has one (the route exists from then on); returns how many came."""
    got: list = []
    eventually(lambda: publish_packet(pub, packet(0, T0, stream="warm-up")) and got.extend(source.poll()) or got,
               10.0, "the first packet through the router")
    got += source.poll(timeout=0.2)
    return len(got)


def gather(source: ZenohSource, last_seq: int, what: str) -> list:
    """Poll until the packet with ``last_seq`` has come; everything polled, in order."""
    got: list = []
    eventually(lambda: got.extend(source.poll(timeout=0.2)) or (got and got[-1].seq == last_seq), 10.0, what)
    return got


def test_published_packets_arrive_with_seq_device_time_stream_and_arrival_time(two_sessions):
    a, b = two_sessions
    ticks = iter(range(T0, T0 + 10**12, MS))
    with ZenohSource(b, KEYS, "op1", clock=lambda: next(ticks)) as source, \
            Publisher(a, KEYS.teleop_input("op1"), OperatorInput, drop_when_congested=False) as pub:
        warm = routed(pub, source)
        left = side((0.1, 0.2, 0.3), (0.0, 0.0, 1.0, 0.0), fingers=[0.3] * 4, name="left")
        for seq in (1, 2, 3):
            publish_packet(pub, packet(seq, T0, T0 - seq * MS, left=left, stream="quest-1", buttons={"engage": 1}))
        got = gather(source, 3, "three packets")
        assert [p.seq for p in got] == [1, 2, 3] and {p.stream for p in got} == {"quest-1"}
        assert [p.device_ns for p in got] == [T0 - MS, T0 - 2 * MS, T0 - 3 * MS]
        assert all(p.transport == "zenoh" and p.operator_id == "op1" for p in got)
        arrivals = [p.arrival_ns for p in got]
        assert arrivals == sorted(arrivals) and arrivals[0] > T0  # stamped by the source's clock on arrival
        np.testing.assert_array_equal(got[0].left.quat_wxyz, [0.0, 0.0, 1.0, 0.0])
        assert dict(got[0].buttons) == {"engage": 1.0}
        assert source.stats()["received"] == source.stats()["delivered"] == warm + 3


def test_bad_samples_and_another_operators_messages_are_counted_not_delivered(two_sessions):
    a, b = two_sessions
    with ZenohSource(b, KEYS, "op1") as source, Publisher(a, KEYS.teleop_input("op1"), OperatorInput) as pub:
        warm = routed(pub, source)
        a.put(KEYS.teleop_input("op1"), b"\x92\x01\x02")  # a msgpack list, not a message
        hand = HandInput(pos=[0.0, 0.0, 0.0], quat_wxyz=[1.0, 0.0, 0.0, 0.0])
        pub.put(OperatorInput.create(seq=5, operator_id="op2", left=hand, right=hand))  # on op1's key
        publish_packet(pub, packet(6, T0))
        assert [p.seq for p in gather(source, 6, "the good packet")] == [6]
        s = eventually(lambda: (st := source.stats())["bus_rejected"] == 1 and st, 10.0, "the rejection count")
        assert s["rejected_operator_id"] == 1 and s["received"] == warm + 1
        assert "op2" in s["last_error"]


def test_the_queue_is_bounded_and_latest_keeps_only_the_newest(two_sessions):
    a, b = two_sessions
    with ZenohSource(b, KEYS, "op1", capacity=4) as source, \
            Publisher(a, KEYS.teleop_input("op1"), OperatorInput, drop_when_congested=False) as pub:
        warm = routed(pub, source)
        for seq in range(1, 11):
            publish_packet(pub, packet(seq, T0))
        eventually(lambda: source.stats()["received"] == warm + 10, 10.0, "ten packets")
        assert source.latest().seq == 10
        s = source.stats()
        assert (s["overflowed"], s["skipped"]) == (6, 3)  # 4 kept of 10; latest() passed over 3 of them
        assert source.poll(timeout=0.05) == []


def test_one_operator_per_source():
    with pytest.raises(ValueError, match="operator_id: one operator per source"):
        ZenohSource(None, KEYS, "*")
