"""The run report's latency from message stamps: each chunk matched to its observation and to the robot tick that
applied it (the newest of those waiting; older ones superseded); a restarted robot starts its count again. And the frame
sampler keeps frames evenly spread over a run of any length."""

from __future__ import annotations

import numpy as np
import pytest

from services.report.latency import LatencyTracker
from services.report.recorder import FrameSampler
from shared.messages import ActionChunk, Observation, RobotStatus

MS = 1_000_000
Z = np.zeros(24, np.float32)


def obs(seq: int, stamp: int, **kw) -> Observation:
    return Observation.create(seq=seq, stamp_ns=stamp, robot_id="r0", q=Z, dq=Z, last_command=Z, **kw)


def chunk(obs_seq: int, obs_stamp: int, stamp: int) -> ActionChunk:
    return ActionChunk.create(stamp_ns=stamp, robot_id="r0", obs_seq=obs_seq, obs_stamp_ns=obs_stamp,
                              actions=np.zeros((4, 24), np.float32))


def status(tick: int, stamp: int, received: int) -> RobotStatus:
    return RobotStatus.create(stamp_ns=stamp, robot_id="r0", mode="policy", tick=tick,
                              counters={"chunks_received": received, "inputs_superseded": 7})


def test_chunks_are_matched_to_their_observation_and_to_the_tick_that_applied_them():
    t = LatencyTracker()
    t.on_obs(obs(10, 1000 * MS))
    t.on_chunk(chunk(10, 1000 * MS, 1020 * MS), arrived_ns=1021 * MS)  # answers obs 10
    t.on_status(status(11, 1033 * MS, received=1))  # the robot applied it on tick 11
    t.on_chunk(chunk(9, 990 * MS, 1040 * MS), arrived_ns=1041 * MS)  # answers an observation not seen here
    t.on_chunk(chunk(11, 1033 * MS, 1050 * MS), arrived_ns=1051 * MS)
    t.on_chunk(chunk(12, 1066 * MS, 1070 * MS), arrived_ns=1090 * MS)  # arrives after the next status
    t.on_status(status(12, 1066 * MS, received=2))  # of the two that had arrived, the newest was applied
    a, b, c, d = t.records
    assert a["matched_obs"] and not b["matched_obs"] and t.unmatched_obs == 3  # only obs 10 was seen
    assert (a["inference_ms"], a["delivery_ms"], a["total_ms"], a["applied_tick"]) == (20.0, 13.0, 33.0, 11)
    assert b["applied_ns"] is None and c["applied_tick"] == 12 and d["applied_ns"] is None
    assert c["total_ms"] == pytest.approx(33.0) and t.superseded == 1
    s = t.stats()
    assert (s["chunks"], s["applied"], s["superseded"], s["matched_obs"]) == (4, 2, 1, 1)
    assert s["total_ms"]["n"] == 2 and s["total_ms"]["max"] == pytest.approx(33.0)


def test_a_chunk_applied_by_the_robot_before_it_arrived_here_gets_that_status():
    t = LatencyTracker()
    t.on_status(status(5, 500 * MS, received=1))
    t.on_chunk(chunk(4, 480 * MS, 490 * MS))
    assert t.records[0]["applied_tick"] == 5 and t.records[0]["delivery_ms"] == pytest.approx(10.0)


def test_a_restarted_robot_starts_its_count_again():
    t = LatencyTracker()
    for i in range(2):
        t.on_chunk(chunk(i, i * 100 * MS, i * 100 * MS + 5 * MS), arrived_ns=i * 100 * MS + 6 * MS)
        t.on_status(status(i + 1, i * 100 * MS + 33 * MS, received=i + 1))
    t.on_chunk(chunk(3, 300 * MS, 305 * MS), arrived_ns=306 * MS)  # never applied by the old process
    t.on_status(status(1, 900 * MS, received=0))  # a new robot process
    t.on_chunk(chunk(1, 880 * MS, 890 * MS), arrived_ns=891 * MS)
    t.on_status(status(2, 933 * MS, received=1))
    assert t.robot_restarts == 1
    assert [r["applied_tick"] for r in t.records] == [1, 2, None, 2]


def test_the_frame_sampler_keeps_frames_evenly_spread():
    f = FrameSampler(keep=4, period_s=1.0)
    img = np.zeros((8, 8, 3), np.uint8)
    for k in range(100):  # 10 s at 10 Hz
        f.offer(obs(k, k, images={"top": img}, step=k), k / 10)
    times = [x["t"] for x in f.frames]
    assert times == [0.0, 4.0, 8.0] and f.period_s == 4.0  # halved twice: every 4 s
    assert [x["t"] for x in f.strip(2)] == [times[0], times[-1]]
    with pytest.raises(ValueError, match="keep"):
        FrameSampler(keep=1)


def test_a_chunk_the_robot_took_but_that_never_arrived_here_is_counted_missed():
    t = LatencyTracker()
    t.on_status(status(5, 500 * MS, received=1))  # took a chunk this process never saw
    t.on_chunk(chunk(5, 490 * MS, 510 * MS), arrived_ns=511 * MS)  # published after that status: another one
    t.on_status(status(6, 533 * MS, received=2))
    assert t.missed == 1 and t.records[0]["applied_tick"] == 6
