"""Latest-only subscription and typed publishers, over real zenoh sessions through an embedded router."""

from __future__ import annotations

import numpy as np
import pytest

from shared.bus import LatestSubscriber, Publisher
from shared.keys import Keys
from shared.messages import JointCommand, Observation
from tests.conftest import eventually


def _cmd(robot: str, seq: int) -> JointCommand:
    return JointCommand.create(seq=seq, robot_id=robot, q_target=np.full(24, seq * 1e-3))


def _until_routed(pub: Publisher, msg: JointCommand, received) -> None:
    """Publish ``msg`` until the subscriber has it: the route exists from then on."""
    eventually(lambda: pub.put(msg) and received(), 10.0, f"first message on {pub.key}")


def test_slow_consumer_gets_only_the_newest_per_robot(two_sessions):
    a, b = two_sessions
    keys = Keys()
    latest = LatestSubscriber(b, keys.robot_teleop_cmd("*"), JointCommand)
    pubs = {r: Publisher(a, keys.robot_teleop_cmd(r), JointCommand, drop_when_congested=False) for r in ("r0", "r1")}
    for r, p in pubs.items():  # warm-up messages so routes exist, then a burst
        _until_routed(p, _cmd(r, 0), lambda r=r: latest.peek(keys.robot_teleop_cmd(r)) is not None)
    start = latest.stats.received
    for seq in range(1, 200):
        for r, p in pubs.items():
            p.put(_cmd(r, seq))
    eventually(lambda: latest.stats.received >= start + 398, 10.0, "the burst")
    m0, k0 = latest.take(keys.robot_teleop_cmd("r0"))
    m1, k1 = latest.take(keys.robot_teleop_cmd("r1"))
    assert (m0.header.seq, m1.header.seq) == (199, 199) and k0.endswith("r0/cmd/teleop")
    assert latest.take(timeout=0.05) is None  # nothing fresh left: no backlog
    assert latest.overwritten >= 398
    assert latest.peek(k0)[0].header.seq == 199  # still readable without taking
    pubs["r1"].put(_cmd("r1", 500))
    m, k = latest.take(timeout=5.0)
    assert m.header.seq == 500 and m.robot_id == "r1"


def test_bad_payload_on_a_latest_stream_is_counted_and_the_next_one_delivered(two_sessions):
    a, b = two_sessions
    key = Keys().robot_teleop_cmd("r0")
    latest = LatestSubscriber(b, key, JointCommand)
    pub = Publisher(a, key, JointCommand)
    _until_routed(pub, _cmd("r0", 0), lambda: latest.stats.received > 0)
    latest.take()
    a.put(key, b"\x92\x01\x02")  # a msgpack list, not a message
    pub.put(_cmd("r0", 1))
    # late copies of the warm-up message (seq 0) may still arrive: wait for seq 1 itself
    eventually(lambda: latest.stats.rejected == 1 and (latest.peek(key) or (None,))[0].header.seq == 1, 10.0,
               "the rejection, then seq 1")
    assert latest.take(timeout=1.0)[0].header.seq == 1
    assert "top level must be a map" in latest.stats.last_error


def test_publisher_refuses_the_wrong_type(two_sessions):
    a, _ = two_sessions
    pub = Publisher(a, Keys().robot_obs("r0"), Observation)
    with pytest.raises(TypeError, match="sends Observation, got JointCommand"):
        pub.put(_cmd("r0", 0))
