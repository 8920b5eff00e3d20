"""Chunk executor: latency-aware start (past steps skipped, not replayed), stale chunks, exhaustion; and the
runtime mapping obs_seq / obs_stamp_ns to the tick a chunk's first step was meant for."""

from __future__ import annotations

import time

import numpy as np
import pytest

from robot_runtime import ChunkExecutor
from shared import action_layout as al
from tests.robot_runtime.helpers import chunk_for, make_runtime, ramp, run_ticks


def _chunk(h=10, d=1):
    return np.arange(h * d, dtype=float).reshape(h, d)


def test_past_steps_are_skipped_not_replayed():
    ex = ChunkExecutor()
    res = ex.submit(_chunk(), first_tick=10, t_now=13, seq=1)
    assert res.accepted and res.skipped == 3 and res.n_overlap == 0
    assert ex.action_at(13)[0] == 3.0  # step 3 runs at tick 13: steps 0..2 (ticks 10..12) are gone
    assert ex.action_at(12) is None
    assert ex.action_at(19)[0] == 9.0 and ex.action_at(20) is None  # the 7 remaining steps, then exhausted


def test_latency_and_blending_together_follow_eq19_with_t_prime_the_arrival_tick():
    ex = ChunkExecutor()
    ex.submit(np.zeros((50, 1)), 0, 0, seq=1)
    res = ex.submit(np.ones((50, 1)), first_tick=20, t_now=25, seq=2)  # computed for 20, arrives at 25
    assert res.skipped == 5 and res.n_overlap == 50 + 0 - 25
    assert ex.action_at(25)[0] == pytest.approx(1 / 26)  # eta_0 with N_ov = 25
    assert ex.action_at(50)[0] == 1.0


def test_stale_chunk_is_rejected_and_the_plan_kept():
    ex = ChunkExecutor()
    ex.submit(_chunk(), 0, 0, seq=1)
    res = ex.submit(_chunk(), first_tick=0, t_now=12, seq=2)
    assert not res.accepted and "stale" in res.reason
    assert ex.active_seq == 1


def test_future_chunk_starts_now():
    ex = ChunkExecutor()
    res = ex.submit(_chunk(), first_tick=20, t_now=5, seq=1)
    assert res.accepted and res.skipped == 0 and ex.action_at(5)[0] == 0.0


def test_new_chunk_mid_window_makes_the_blended_in_chunk_the_old_one():
    ex = ChunkExecutor()
    ex.submit(np.zeros((50, 1)), 0, 0, seq=1)
    ex.submit(np.ones((50, 1)), 10, 10, seq=2)
    assert ex.active_seq == 1
    ex.submit(np.full((50, 1), 2.0), 15, 15, seq=3)
    assert ex.active_seq == 2  # the "old" chunk of the new window
    assert ex.action_at(15 + 45)[0] == 2.0 and ex.active_seq == 3


def test_runtime_maps_obs_seq_to_the_next_tick_and_skips_by_latency():
    rt, robot, sink, clock = make_runtime()
    run_ticks(rt, clock, 3)
    obs = sink.obs[-1]  # published at the end of tick 2: its chunk drives ticks 3, 4, ...
    actions = ramp(50, step=0.01)
    run_ticks(rt, clock, 4)  # the policy took 4 ticks: steps for ticks 3..6 are in the past
    rt.submit_chunk(chunk_for(rt, sink, actions, obs=obs))
    rt.tick()
    np.testing.assert_allclose(robot.sent[-1], actions[4], atol=1e-6)
    assert rt.counters["chunk_steps_skipped"] == 4 and rt.counters["chunk_obs_unknown"] == 0
    assert rt.mode == "policy"


def test_runtime_estimates_lateness_from_the_stamp_for_an_unknown_observation():
    rt, robot, sink, clock = make_runtime()
    run_ticks(rt, clock, 2)
    ch = chunk_for(rt, sink, ramp(50, step=0.01))
    ch = ch.model_copy(update={"obs_seq": 10_000, "obs_stamp_ns": time.time_ns() - int(5.5 * al.CONTROL_DT * 1e9)})
    rt.submit_chunk(ch)
    rt.tick()
    assert rt.counters["chunk_obs_unknown"] == 1 and rt.counters["chunk_steps_skipped"] == 5
    np.testing.assert_allclose(robot.sent[-1], ch.actions[5], atol=1e-6)


def test_runtime_rejects_chunks_with_another_dt_or_robot():
    rt, robot, sink, clock = make_runtime()
    run_ticks(rt, clock, 1)
    ch = chunk_for(rt, sink, ramp(50))
    rt.submit_chunk(ch.model_copy(update={"dt": 0.1}))
    rt.tick()
    rt.submit_chunk(ch.model_copy(update={"robot_id": "other"}))
    rt.tick()
    assert rt.counters["chunks_rejected"] == 1 and rt.counters["wrong_robot"] == 1
    assert rt.counters["chunks_accepted"] == 0 and rt.mode == "idle"
