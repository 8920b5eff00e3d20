"""The tracking gate, on hand-made packets and a manual clock: live after recover_packets good packets, short gaps
bridged (held, or extrapolated at the last velocity by hand-computed amounts), HOLD past the gap budget, RELEASE
past release_after_s (latched until rearm), recovery, untracked and stale input ageing a side."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.teleop.hygiene import HygieneConfig, InputHygiene
from services.teleop.poses import matrix_to_quat
from tests.teleop.helpers import MS, ManualClock, packet, side

CFG = HygieneConfig(gap_budget_s=0.1, release_after_s=1.0, recover_packets=3, max_extrapolation_s=0.05)


def moving(seq: int, clock: ManualClock, tracked=True, right_tracked=True):
    """Left wrist moving 1 cm and turning 0.01 rad about z per 10 ms packet (1 m/s, 1 rad/s)."""
    rot = pin.exp3(np.array([0.0, 0.0, 0.01 * seq]))
    left = side((0.01 * seq, 0.2, 1.0), matrix_to_quat(rot), tracked, name="left")
    right = side((0.3, -0.2, 1.0), tracked=right_tracked, name="right")
    return packet(seq, clock(), clock() - 2 * MS, left=left, right=right)


def feed(h: InputHygiene, clock: ManualClock, seqs, step_ms=10, **kw):
    out = None
    for s in seqs:
        out = h.step([moving(s, clock, **kw)])
        clock.advance(step_ms)
    clock.advance(-step_ms)  # the clock stays at the last packet's arrival
    return out


def test_live_only_after_recover_packets_good_packets():
    clock = ManualClock()
    h = InputHygiene(CFG, clock=clock)
    assert h.tick().state == "waiting" and h.tick().age_s == float("inf")
    states = []
    for s in range(1, 5):
        states.append(h.step([moving(s, clock)]).state)
        clock.advance(10)
    assert states == ["waiting", "waiting", "live", "live"]


def test_a_short_gap_is_extrapolated_at_the_last_velocity_then_held():
    clock = ManualClock()
    h = InputHygiene(CFG, clock=clock)
    d = feed(h, clock, range(1, 6))
    assert d.state == "live" and d.bridged == ()
    np.testing.assert_allclose(d.inputs["left"].position, [0.05, 0.2, 1.0])
    clock.advance(20)  # 20 ms without a packet: +2 cm at 1 m/s, +0.02 rad at 1 rad/s
    d = h.tick()
    assert (d.state, d.bridged) == ("bridging", ("left", "right"))
    np.testing.assert_allclose(d.inputs["left"].position, [0.07, 0.2, 1.0], atol=1e-12)
    np.testing.assert_allclose(pin.log3(d.inputs["left"].rotation), [0.0, 0.0, 0.07], atol=1e-12)
    np.testing.assert_allclose(d.inputs["right"].position, [0.3, -0.2, 1.0])  # not moving: stays
    clock.advance(60)  # 80 ms: extrapolation stops at 50 ms past the last sample
    d = h.tick()
    assert d.state == "bridging" and d.age_s == pytest.approx(0.08)
    np.testing.assert_allclose(d.inputs["left"].position, [0.10, 0.2, 1.0], atol=1e-12)
    assert h.stats()["extrapolated"] == 4  # both sides, twice (the right one at zero velocity)


def test_without_extrapolation_a_gap_holds_the_last_pose():
    clock = ManualClock()
    h = InputHygiene(HygieneConfig(extrapolate=False), clock=clock)
    feed(h, clock, range(1, 6))
    clock.advance(30)
    d = h.tick()
    assert d.state == "bridging"
    np.testing.assert_allclose(d.inputs["left"].position, [0.05, 0.2, 1.0])


def test_a_prolonged_gap_holds_then_releases_and_stays_released_until_rearmed():
    clock = ManualClock()
    h = InputHygiene(CFG, clock=clock)
    feed(h, clock, range(1, 6))
    clock.advance(100)
    assert h.tick().state == "bridging"  # at the budget
    clock.advance(1)
    d = h.tick()
    assert (d.state, d.inputs, d.changed) == ("hold", None, True)
    assert d.packet.seq == 5  # the newest accepted packet is still reported (buttons)
    clock.advance(899)
    assert h.tick().state == "hold"
    clock.advance(1)
    d = h.tick()
    assert (d.state, d.inputs, d.changed) == ("released", None, True)
    clock.advance(10)
    d = feed(h, clock, (6, 7))  # the operator is back: still released (latched), nothing to retarget
    assert (d.state, d.inputs) == ("released", None)
    h.rearm()
    assert h.tick().state == "waiting"  # 2 good packets so far, 3 needed
    clock.advance(10)
    assert h.step([moving(8, clock)]).state == "live"
    s = h.stats()
    assert (s["holds"], s["releases"], s["recoveries"]) == (1, 1, 0)


def test_hold_recovers_after_recover_packets_good_packets_before_the_release():
    clock = ManualClock()
    h = InputHygiene(CFG, clock=clock)
    feed(h, clock, range(1, 6))
    clock.advance(300)
    assert h.tick().state == "hold"
    states = []
    for s in range(6, 10):
        states.append(h.step([moving(s, clock)]).state)
        clock.advance(10)
    assert states == ["hold", "hold", "live", "live"]
    assert h.stats()["recoveries"] == 1


def test_an_untracked_required_side_ages_like_silence_and_a_one_off_blip_is_bridged():
    clock = ManualClock()
    h = InputHygiene(CFG, clock=clock)
    feed(h, clock, range(1, 6))
    clock.advance(10)
    d = h.step([moving(6, clock, right_tracked=False)])
    assert d.state == "bridging" and d.bridged == ("right",) and d.inputs["right"].tracked
    np.testing.assert_allclose(d.inputs["left"].position, [0.06, 0.2, 1.0])  # the tracked side is live
    clock.advance(10)
    d = feed(h, clock, range(7, 18), right_tracked=False)  # 120 ms untracked in all
    assert d.state == "hold" and d.inputs is None
    assert h.stats()["untracked_right"] == 12


def test_a_side_outside_required_sides_is_passed_on_untracked_and_never_holds():
    clock = ManualClock()
    h = InputHygiene(HygieneConfig(required_sides=("left",)), clock=clock)
    feed(h, clock, range(1, 6))
    clock.advance(10)
    d = feed(h, clock, range(6, 30), right_tracked=False)
    assert d.state == "live" and not d.inputs["right"].tracked  # the retargeter holds that arm and hand
    assert d.inputs["left"].tracked


def test_rejected_packets_never_become_inputs_and_stale_input_leads_to_hold():
    clock = ManualClock()
    h = InputHygiene(CFG, clock=clock)
    feed(h, clock, range(1, 6))
    clock.advance(10)
    d = h.step([moving(3, clock)])  # reordered: rejected, the newest accepted pose is bridged
    assert d.state == "bridging" and d.packet.seq == 5
    late = [moving(s, clock) for s in range(6, 20)]
    clock.advance(200)  # they all waited 200 ms in a queue: stale, so the side is lost
    d = h.step(late)
    assert d.state == "hold" and h.stats()["stale_arrival"] == 14 and h.stats()["out_of_order"] == 1
