"""What every robot_sim service process must do over the bus, whatever its backend (used by test_service*)."""

from __future__ import annotations

import numpy as np

from shared import action_layout as al
from shared.bus import Publisher, alive_services
from shared.messages import ActionChunk, JointCommand, TakeoverEvent
from tests.conftest import eventually
from tests.robot_sim.bus_client import KEYS

DT = al.CONTROL_DT


def check_publishes_at_control_rate(col, cameras, hw, n=45):
    obs = col.wait(lambda c: c.obs[-n:] if len(c.obs) >= n else None, 20.0, f"{n} observations")
    seqs = [o.header.seq for o in obs]
    assert all(b > a for a, b in zip(seqs, seqs[1:])), seqs
    gaps = np.diff([o.header.stamp_ns for o in obs]) / 1e9
    # one observation per control tick: the median spacing is the control period (loose bounds: shared cores)
    assert 0.5 * DT < float(np.median(gaps)) < 2.0 * DT, gaps
    assert np.median(np.diff(seqs)) == 1
    last = obs[-1]
    assert set(last.images) == set(cameras)
    for cam in cameras:
        assert np.asarray(last.images[cam]).shape == (*hw, 3)
    assert last.q.shape == (24,) and last.mode in ("idle", "hold", "stopped")
    return last


def _status(col, pred, what, timeout=10.0):
    return col.wait(lambda c: next((s for s in reversed(c.status) if pred(s)), None), timeout, what)


def check_takeover_teleop_and_chunks(session, col, robot_id):
    take = Publisher(session, KEYS.robot_takeover(robot_id), TakeoverEvent, drop_when_congested=False)
    cmd_pub = Publisher(session, KEYS.robot_teleop_cmd(robot_id), JointCommand)
    chunk_pub = Publisher(session, KEYS.robot_chunk(robot_id), ActionChunk)
    take.put(TakeoverEvent.create(source="test", robot_id=robot_id, kind="request", operator_id="op-test"))
    ev = col.wait(lambda c: next((e for e in c.events if e.kind == "engaged"), None), 10.0, "engaged event")
    assert ev.operator_id == "op-test" and ev.header.source.startswith("robot_sim")
    base = np.asarray(col.obs[-1].last_command, np.float64)
    target = base.copy()
    target[al.index("left_joint1")] += 0.2  # two ticks of the default rate limit
    target[al.index("right_hand_index")] = 0.3
    sent = iter(range(10**6))

    def executed():
        cmd_pub.put(JointCommand.create(seq=next(sent), source="test", robot_id=robot_id, q_target=target))
        with col.lock:
            recent = col.obs[-5:]
        return [o for o in recent if o.mode == "teleop" and np.allclose(o.last_command, target, atol=1e-5)]

    eventually(executed, 10.0, "the teleop command executed", interval=DT)
    # a chunk while teleop is engaged is ignored
    obs = col.obs[-1]
    chunk_pub.put(ActionChunk.create(seq=1, source="test", robot_id=robot_id, obs_seq=obs.header.seq,
                                     obs_stamp_ns=obs.header.stamp_ns, actions=np.tile(base, (50, 1))))
    _status(col, lambda s: s.counters.get("chunks_ignored_teleop", 0) >= 1, "chunk ignored while teleop")
    take.put(TakeoverEvent.create(source="test", robot_id=robot_id, kind="released", operator_id="op-test"))
    _status(col, lambda s: s.counters.get("takeover_released", 0) >= 1, "release applied")
    # the policy drives again: a chunk from the newest observation is executed
    obs = col.obs[-1]
    start = np.asarray(obs.last_command, np.float64)
    actions = start[None, :] + 0.002 * np.arange(1, 51)[:, None] * np.ones(24)
    actions = np.clip(actions, al.LOWER, al.UPPER).astype(np.float32)
    chunk_pub.put(ActionChunk.create(seq=7, source="test", robot_id=robot_id, obs_seq=obs.header.seq,
                                     obs_stamp_ns=obs.header.stamp_ns, actions=actions))
    hit = col.wait(lambda c: next((o for o in c.obs if o.header.seq > obs.header.seq and o.mode == "policy"
                                   and np.isclose(actions, o.last_command, atol=1e-6).all(axis=1).any()), None),
                   10.0, "a chunk step executed")
    row = int(np.flatnonzero(np.isclose(actions, hit.last_command, atol=1e-6).all(axis=1))[0])
    assert row >= hit.header.seq - obs.header.seq - 1  # steps in the past were skipped, never replayed
    st = _status(col, lambda s: s.active_chunk_seq == 7, "chunk 7 active")
    assert st.counters["chunks_accepted"] >= 1
    for p in (take, cmd_pub, chunk_pub):
        p.close()


def check_survives_bad_messages_and_watchdog(session, col, robot_id):
    before = col.status[-1].counters.get("bad_messages", 0)
    n_obs = len(col.obs)
    for key in (KEYS.robot_chunk(robot_id), KEYS.robot_teleop_cmd(robot_id), KEYS.robot_takeover(robot_id)):
        session.put(key, b"\x00garbage")
        session.put(key, b"\x81\xa6header\xc0")
    _status(col, lambda s: s.counters.get("bad_messages", 0) >= before + 6, "bad messages counted")
    col.wait(lambda c: len(c.obs) > n_obs + 10, 10.0, "observations after the bad messages")
    # the chunk runs out and nothing else comes: hold, then safe stop
    _status(col, lambda s: s.mode == "hold" and s.safety.watchdog_hold, "watchdog hold", 15.0)
    _status(col, lambda s: s.mode == "stopped" and s.safety.safe_stop, "safe stop", 15.0)


def check_alive(session, robot_id):
    eventually(lambda: ("robot_sim", robot_id) in alive_services(session, KEYS, timeout=0.5), 10.0,
               f"liveliness token robot_sim/{robot_id}")
