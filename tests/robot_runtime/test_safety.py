"""Safety layer under fuzzed commands (huge, NaN/Inf, jumps, wrong shapes): the commands that reach the robot
never leave the joint limits and never move a channel more than max_rate * dt per tick."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_runtime import SafetyLayer
from shared import action_layout as al
from shared.hal import JointLimits
from shared.messages import JointCommand
from tests.robot_runtime.helpers import DT, make_runtime, run_ticks, takeover

LIM = JointLimits.default()
MAX_STEP = al.MAX_RATE * DT
SPECIAL = st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0])


@st.composite
def commands(draw):
    kind = draw(st.sampled_from(["huge", "nonfinite", "jump", "near", "shape"]))
    if kind == "huge":
        return np.array(draw(st.lists(st.floats(-1e9, 1e9), min_size=24, max_size=24)))
    if kind == "nonfinite":
        q = np.array(draw(st.lists(st.floats(-5, 5), min_size=24, max_size=24)))
        q[draw(st.integers(0, 23))] = draw(SPECIAL)
        return q
    if kind == "jump":  # from one limit to the other
        side = np.array(draw(st.lists(st.booleans(), min_size=24, max_size=24)))
        return np.where(side, al.UPPER, al.LOWER)
    if kind == "near":
        return al.REST + np.array(draw(st.lists(st.floats(-0.05, 0.05), min_size=24, max_size=24)))
    return np.zeros(draw(st.sampled_from([0, 23, 25])))


def _check(out, prev):
    assert out.shape == (24,) and np.isfinite(out).all()
    assert np.all(out >= al.LOWER) and np.all(out <= al.UPPER)
    assert np.all(np.abs(out - prev) <= MAX_STEP + 1e-12)


@settings(max_examples=150, deadline=None)
@given(st.lists(commands(), min_size=1, max_size=40))
def test_filter_never_exceeds_limits_or_rates(seq):
    layer = SafetyLayer(LIM, DT)
    layer.reset(al.REST)
    prev = layer.last_safe.copy()
    for q in seq:
        out, rep = layer.filter(q)
        _check(out, prev)
        if q.shape != (24,) or not np.isfinite(q).all():
            assert rep.nonfinite_rejected and np.array_equal(out, prev)
        prev = out


@settings(max_examples=40, deadline=None)
@given(st.lists(commands(), min_size=1, max_size=30))
def test_runtime_sends_only_safe_commands_even_unvalidated(seq):
    rt, robot, sink, clock = make_runtime()
    rt.submit_takeover(takeover("request"))
    run_ticks(rt, clock, 1)
    for q in seq:
        if q.shape == (24,):  # bypass message validation: the safety layer is the last line
            rt.submit_teleop(JointCommand.model_construct(header=None, robot_id="r1", q_target=q))
        run_ticks(rt, clock, 1)
    sent = np.array(robot.sent)
    assert np.all(sent >= al.LOWER) and np.all(sent <= al.UPPER)
    assert np.all(np.abs(np.diff(sent, axis=0)) <= MAX_STEP + 1e-12)


def test_flags_and_counters_reach_the_status():
    rt, robot, sink, clock = make_runtime(status_every=1)
    rt.submit_takeover(takeover("request"))
    run_ticks(rt, clock, 1)
    big = al.REST.copy()
    big[0] = 50.0
    rt.submit_teleop(JointCommand.model_construct(header=None, robot_id="r1", q_target=big))
    run_ticks(rt, clock, 1)
    st_ = sink.statuses[-1]
    assert st_.safety.clipped and st_.safety.rate_limited and not st_.safety.nonfinite_rejected
    assert robot.sent[-1][0] == pytest.approx(al.REST[0] + MAX_STEP[0])
    nan = al.REST.copy()
    nan[3] = np.nan
    rt.submit_teleop(JointCommand.model_construct(header=None, robot_id="r1", q_target=nan))
    run_ticks(rt, clock, 1)
    st_ = sink.statuses[-1]
    assert st_.safety.nonfinite_rejected and st_.counters["safety_nonfinite_rejected"] == 1
    assert st_.counters["safety_clipped"] == 1 and np.isfinite(robot.sent[-1]).all()


def test_rate_scale_setting_scales_the_step():
    layer = SafetyLayer(LIM, DT, rate_scale=0.5)
    layer.reset(al.REST)
    out, rep = layer.filter(al.UPPER)
    assert rep.rate_limited and rep.clipped is False
    np.testing.assert_allclose(np.abs(out - al.REST), np.minimum(0.5 * MAX_STEP, np.abs(al.UPPER - al.REST)))
