"""Source mux: request -> engaged / rejected (with reasons), release, chunks ignored while teleop is engaged."""

from __future__ import annotations

import numpy as np

from robot_runtime import SourceMux
from shared import action_layout as al
from tests.robot_runtime.helpers import chunk_for, make_runtime, ramp, run_ticks, takeover, teleop


def test_request_engages_and_only_the_holder_releases():
    mux = SourceMux()
    cmd = al.REST.copy()
    assert mux.request("a", cmd, None).kind == "engaged" and mux.source == "teleop"
    d = mux.request("b", cmd, None)
    assert d.kind == "rejected" and "held by operator 'a'" in d.reason
    assert mux.release("b") is None and mux.holder == "a"
    assert mux.release("a").kind == "released" and mux.source == "policy"


def test_request_rejected_when_preview_is_not_aligned():
    mux = SourceMux(arm_tolerance=0.1, hand_tolerance=0.2)
    preview = al.REST.copy()
    preview[al.index("right_joint3")] += 0.3
    d = mux.request("a", al.REST, preview)
    assert d.kind == "rejected" and "right_joint3" in d.reason and mux.holder is None
    preview = al.REST.copy()
    preview[al.index("left_hand_index")] += 0.15
    assert mux.request("a", al.REST, preview).kind == "engaged"


def test_runtime_publishes_decisions_and_ignores_chunks_while_teleop_engaged():
    rt, robot, sink, clock = make_runtime()
    run_ticks(rt, clock, 2)
    rt.submit_takeover(takeover("request", "op1"))
    run_ticks(rt, clock, 1)
    assert [e.kind for e in sink.events] == ["engaged"] and sink.events[-1].operator_id == "op1"
    rt.submit_takeover(takeover("request", "op2"))
    run_ticks(rt, clock, 1)
    assert sink.events[-1].kind == "rejected" and "op1" in sink.events[-1].reason
    held = robot.sent[-1].copy()
    rt.submit_chunk(chunk_for(rt, sink, ramp(50, step=0.02)))
    run_ticks(rt, clock, 1)
    assert rt.counters["chunks_ignored_teleop"] == 1 and rt.executor.active_seq is None
    np.testing.assert_allclose(robot.sent[-1], held)  # the chunk did not move the robot
    q = al.REST.copy()
    q[0] += 0.05
    rt.submit_teleop(teleop(q))
    run_ticks(rt, clock, 1)
    assert rt.mode == "teleop"
    np.testing.assert_allclose(robot.sent[-1], q, atol=1e-6)
    rt.submit_takeover(takeover("released", "op1"))
    run_ticks(rt, clock, 1)
    rt.submit_chunk(chunk_for(rt, sink, ramp(50, start=robot.sent[-1], step=0.001)))
    run_ticks(rt, clock, 1)
    assert rt.mode == "policy" and rt.counters["chunks_accepted"] == 1
    # the runtime's own decisions echoed back by the bus are no-ops
    for ev in list(sink.events):
        rt.submit_takeover(ev)
    run_ticks(rt, clock, 1)
    assert rt.mux.holder is None and rt.counters["takeover_ignored"] >= 2


def test_teleop_commands_are_ignored_unless_engaged():
    rt, robot, sink, clock = make_runtime()
    run_ticks(rt, clock, 1)
    q = al.REST.copy()
    q[0] += 0.05
    rt.submit_teleop(teleop(q))
    run_ticks(rt, clock, 2)
    assert rt.counters["teleop_ignored"] == 1 and rt.mode == "idle"
    np.testing.assert_allclose(robot.sent[-1], al.REST)


def test_misaligned_preview_is_rejected_with_reason():
    rt, robot, sink, clock = make_runtime(takeover_arm_tolerance=0.1)
    run_ticks(rt, clock, 1)
    q = al.REST.copy()
    q[al.index("left_joint2")] += 0.5
    rt.submit_teleop(teleop(q))
    rt.submit_takeover(takeover("request"))
    run_ticks(rt, clock, 1)
    assert sink.events[-1].kind == "rejected" and "left_joint2" in sink.events[-1].reason
    assert rt.mux.holder is None
