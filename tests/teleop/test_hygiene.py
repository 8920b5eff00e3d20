"""Input hygiene, one rule at a time, on hand-made packet sequences and a manual clock: implausible, stale
(arrival and device age, the device clock's offset estimated or given), superseded streams, duplicates and
reordering rejected and counted per reason; gaps counted; a restarted sender accepted."""

from __future__ import annotations

import pytest

from services.teleop.hygiene import HygieneConfig, InputHygiene, OffsetEstimate
from tests.teleop.helpers import MS, T0, ManualClock, packet, side


def offer_all(h: InputHygiene, packets) -> list[str]:
    return [h.offer(p).reason or "ok" for p in packets]


def test_increasing_fresh_packets_are_accepted_and_skipped_seqs_are_counted_missing():
    clock = ManualClock()
    h = InputHygiene(clock=clock)
    assert offer_all(h, [packet(s, T0) for s in (1, 2, 5, 6)]) == ["ok"] * 4
    s = h.stats()
    assert (s["accepted"], s["missing"], s["out_of_order"], s["streams"]) == (4, 2, 0, 1)


def test_duplicates_and_reordered_packets_are_rejected_and_counted_apart():
    clock = ManualClock()
    h = InputHygiene(clock=clock)
    assert offer_all(h, [packet(s, T0) for s in (1, 3, 3, 2, 4)]) == ["ok", "ok", "duplicate", "out_of_order", "ok"]
    s = h.stats()
    assert (s["accepted"], s["duplicate"], s["out_of_order"], s["missing"]) == (3, 1, 1, 1)
    assert s["last_rejection"] == "out_of_order: seq 2: seq 2 after 3"


def test_a_packet_that_waited_past_the_arrival_budget_is_stale():
    clock = ManualClock()
    h = InputHygiene(HygieneConfig(max_arrival_age_s=0.05), clock=clock)
    arrived = clock()
    clock.advance(50)
    assert h.offer(packet(1, arrived)).accepted  # exactly at the budget
    clock.advance(1)
    v = h.offer(packet(2, arrived))
    assert (v.accepted, v.reason, v.detail) == (False, "stale_arrival", "arrived 51.0 ms ago, budget 50.0 ms")
    assert h.last_seq == 1 and h.stats()["stale_arrival"] == 1


def test_device_age_is_judged_against_the_fastest_recent_path_whatever_the_device_clock():
    """The device clock runs 7 s behind; the usual latency is 5 ms. A packet that took 110 ms is stale (105 ms
    above the best path, budget 100 ms); one that took 100 ms is not."""
    clock = ManualClock()
    h = InputHygiene(HygieneConfig(max_device_age_s=0.1, max_arrival_age_s=1.0), clock=clock)
    offset = -7_000 * MS

    def sent(seq, latency_ms):  # arrives now, sampled latency_ms ago on the device's clock
        return packet(seq, clock(), clock() - int(latency_ms * MS) + offset)

    for seq in range(1, 4):
        assert h.offer(sent(seq, 5)).accepted
        clock.advance(11)
    assert h.offer(sent(4, 105)).accepted  # 100 ms above the best path: at the budget
    clock.advance(11)
    v = h.offer(sent(5, 110))
    assert (v.reason, v.detail) == ("stale_device", "device age 105.0 ms, budget 100.0 ms")


def test_a_given_device_offset_judges_absolute_latency():
    clock = ManualClock()
    h = InputHygiene(HygieneConfig(max_device_age_s=0.1, device_offset_ns=0), clock=clock)
    assert h.offer(packet(1, clock(), clock() - 100 * MS)).accepted
    assert h.offer(packet(2, clock(), clock() - 101 * MS)).reason == "stale_device"  # steady, but too late


def test_the_offset_estimate_is_a_sliding_minimum():
    est = OffsetEstimate(window=3)
    assert [est.add(v) for v in (10, 12, 8, 9, 11, 13, 14)] == [10, 10, 8, 8, 8, 9, 11]


def test_implausible_positions_and_finger_signals_are_invalid():
    clock = ManualClock()
    h = InputHygiene(HygieneConfig(max_position_m=3.0, finger_range=(0.0, 1.0)), clock=clock)
    far = packet(1, T0, right=side((0.0, 4.0, 0.0), name="right"))
    v = h.offer(far)
    assert (v.reason, v.detail) == ("invalid", "right.pos: 4 m from the tracking origin, above 3 m")
    v = h.offer(packet(2, T0, left=side(fingers=[0.2, 1.5], name="left")))
    assert (v.reason, v.detail) == ("invalid", "left.fingers: outside [0, 1] (min 0.2, max 1.5)")
    assert h.offer(packet(3, T0)).accepted and h.stats()["invalid"] == 2


def test_a_new_stream_restarts_the_sequence_and_the_old_stream_is_superseded():
    clock = ManualClock()
    h = InputHygiene(clock=clock)
    assert offer_all(h, [packet(s, T0, stream="conn-1") for s in (100, 101)]) == ["ok", "ok"]
    assert h.offer(packet(0, T0, stream="conn-2")).accepted  # the headset reconnected: seq 0 again
    assert h.offer(packet(102, T0, stream="conn-1")).reason == "superseded"  # the old socket, still draining
    assert h.offer(packet(1, T0, stream="conn-2")).accepted
    s = h.stats()
    assert (s["streams"], s["superseded"], s["missing"]) == (2, 1, 0)


def test_a_sender_restarting_its_seq_on_the_same_stream_is_accepted_past_the_restart_gap():
    clock = ManualClock()
    h = InputHygiene(HygieneConfig(seq_restart_gap=1000), clock=clock)
    assert offer_all(h, [packet(s, T0) for s in (1500, 600, 499, 500)]) == ["ok", "out_of_order", "ok", "ok"]
    assert h.stats()["restarts"] == 1


@pytest.mark.parametrize("change, match", [
    ({"gap_budget_s": 0.0}, "gap_budget_s: must be > 0"),
    ({"release_after_s": 0.05}, "release_after_s: must exceed gap_budget_s"),
    ({"required_sides": ("up",)}, "required_sides"),
    ({"recover_packets": 0}, "recover_packets: must be >= 1"),
    ({"finger_range": (1.0, 0.0)}, "finger_range"),
])
def test_bad_configurations_name_the_field(change, match):
    with pytest.raises(ValueError, match=match):
        HygieneConfig(**change)
