"""Watchdog: stop sending -> hold the last safe command within one period after hold_after_s, then safe stop
after stop_after_s (relaxing to the measured pose); resume as soon as commands return. Visible in RobotStatus."""

from __future__ import annotations


import numpy as np
import pytest

from robot_runtime import Watchdog
from shared import action_layout as al
from tests.robot_runtime.helpers import DT, chunk_for, make_runtime, ramp, run_ticks, takeover, teleop

HOLD, STOP = 0.2, 0.5


def test_watchdog_states():
    wd = Watchdog(HOLD, STOP)
    assert wd.state(0.0) == "idle"
    wd.fresh(1.0)
    assert wd.state(1.0 + HOLD) == "ok" and wd.state(1.0 + HOLD + 1e-6) == "hold"
    assert wd.state(1.0 + STOP) == "hold" and wd.state(1.0 + STOP + 1e-6) == "stop"
    wd.fresh(3.0)
    assert wd.state(3.0) == "ok"
    with pytest.raises(ValueError):
        Watchdog(1.0, 0.5)


def _modes(sink, n):
    return [s.mode for s in sink.statuses[-n:]]


def test_teleop_silence_holds_then_stops_then_resumes():
    rt, robot, sink, clock = make_runtime(hold_after_s=HOLD, stop_after_s=STOP, status_every=1)
    rt.submit_takeover(takeover("request"))
    q = al.REST.copy()
    for i in range(10):  # a live operator stream
        q[0] += 0.02
        rt.submit_teleop(teleop(q))
        run_ticks(rt, clock, 1)
    assert rt.mode == "teleop"
    last = robot.sent[-1].copy()
    t_last = clock.t - DT  # arrival time of the last command
    robot.q, robot.alpha = last + 0.03, 0.0  # stalled off the command (contact): q no longer follows
    seen = []
    while clock.t - t_last <= STOP + 2 * DT:
        age = clock.t - t_last
        run_ticks(rt, clock, 1)
        seen.append((age, sink.statuses[-1]))
    for age, st in seen:
        if age < HOLD - 1e-9:
            assert st.mode == "teleop" and not st.safety.watchdog_hold
        elif HOLD + 1e-9 < age < STOP - 1e-9:
            assert st.mode == "hold" and st.safety.watchdog_hold and not st.safety.safe_stop
        elif age > STOP + 1e-9:
            assert st.mode == "stopped" and st.safety.safe_stop and st.counters["safe_stops"] == 1
    first_hold = min(age for age, st in seen if st.mode == "hold")
    assert HOLD < first_hold <= HOLD + DT  # within one period of the deadline
    first_stop = min(age for age, st in seen if st.mode == "stopped")
    assert STOP < first_stop <= STOP + DT
    held = [i for i, (age, st) in enumerate(seen) if st.mode == "hold"]
    np.testing.assert_allclose(robot.sent[-len(seen) + held[-1]], last)  # holding the last safe command
    run_ticks(rt, clock, 10)
    np.testing.assert_allclose(robot.sent[-1], np.clip(last + 0.03, al.LOWER, al.UPPER), atol=1e-9)
    robot.alpha = 1.0
    q2 = robot.sent[-1].copy()
    q2[1] += 0.01
    rt.submit_teleop(teleop(q2))  # commands return
    run_ticks(rt, clock, 1)
    st = sink.statuses[-1]
    assert st.mode == "teleop" and not st.safety.safe_stop and not st.safety.watchdog_hold
    np.testing.assert_allclose(robot.sent[-1], q2, atol=1e-6)


def test_exhausted_chunk_holds_then_stops_then_new_chunk_resumes():
    rt, robot, sink, clock = make_runtime(hold_after_s=HOLD, stop_after_s=STOP, status_every=1)
    run_ticks(rt, clock, 1)
    assert rt.mode == "idle"  # never commanded: no watchdog
    rt.submit_chunk(chunk_for(rt, sink, ramp(5, step=0.01)))
    run_ticks(rt, clock, 5)
    assert rt.mode == "policy"
    run_ticks(rt, clock, int(HOLD / DT) + 2)
    assert "hold" in _modes(sink, 3)
    run_ticks(rt, clock, int(STOP / DT))
    assert rt.mode == "stopped"
    rt.submit_chunk(chunk_for(rt, sink, ramp(50, start=robot.sent[-1], step=0.001), seq=2))
    run_ticks(rt, clock, 1)
    assert rt.mode == "policy" and rt.counters["watchdog_holds"] == 1 and rt.counters["safe_stops"] == 1


def test_watchdog_fires_after_engage_without_commands():
    rt, robot, sink, clock = make_runtime(hold_after_s=HOLD, stop_after_s=STOP, status_every=1)
    rt.submit_takeover(takeover("request"))
    run_ticks(rt, clock, int(STOP / DT) + 3)
    assert rt.mode == "stopped"
