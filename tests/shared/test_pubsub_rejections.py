"""Typed subscribers over real zenoh sessions: bad samples and failing callbacks are counted and logged, rate
limited (the first few, then one in a hundred with the count), and the callback gets the sample's concrete key."""

from __future__ import annotations

import logging

import numpy as np

from shared import codec
from shared.bus import Publisher, Subscriber
from shared.keys import Keys
from shared.messages import JointCommand
from tests.conftest import eventually


def _cmd(robot: str, seq: int) -> JointCommand:
    return JointCommand.create(seq=seq, robot_id=robot, q_target=np.zeros(24))


def _routed(session, key: str, sub: Subscriber) -> None:
    pub = Publisher(session, key, JointCommand)
    eventually(lambda: pub.put(_cmd("r0", 0)) and sub.stats.received, 10.0, f"first message on {key}")
    pub.close()


def test_bad_samples_are_counted_and_logged_first_five_then_rate_limited(two_sessions, caplog):
    a, b = two_sessions
    key = Keys().robot_teleop_cmd("r0")
    sub = Subscriber(b, key, JointCommand, lambda m, k: None)
    _routed(a, key, sub)
    caplog.set_level(logging.WARNING, logger="ew2d.bus")
    bad = JointCommand.create(robot_id="r0", q_target=np.zeros(24)).model_dump(by_alias=True)
    bad["q_target"] = [0.0] * 23  # the wrong length
    payload = codec.packb(bad)
    for _ in range(12):
        a.put(key, payload)
    eventually(lambda: sub.stats.rejected == 12, 10.0, "12 rejections")
    dropped = [r.getMessage() for r in caplog.records if "dropped bad JointCommand" in r.getMessage()]
    assert len(dropped) == 5, dropped  # the first five; the next logged one is the 100th
    assert all("q_target:" in m for m in dropped)
    assert sub.stats.last_error.startswith(f"{key}: q_target:")


def test_callback_errors_are_counted_and_the_subscriber_keeps_delivering(two_sessions, caplog):
    a, b = two_sessions
    key = Keys().robot_teleop_cmd("r0")
    seen = []

    def callback(msg, k):
        seen.append(msg.header.seq)
        if msg.header.seq == 1:
            raise RuntimeError("boom")

    sub = Subscriber(b, key, JointCommand, callback)
    _routed(a, key, sub)
    caplog.set_level(logging.ERROR, logger="ew2d.bus")
    pub = Publisher(a, key, JointCommand, drop_when_congested=False)
    pub.put(_cmd("r0", 1))
    pub.put(_cmd("r0", 2))
    eventually(lambda: seen[-1:] == [2], 10.0, "seq 2 after the failing callback")
    assert sub.stats.callback_errors == 1 and "callback RuntimeError: boom" in sub.stats.last_error
    assert any("raised: RuntimeError('boom')" in r.getMessage() for r in caplog.records)


def test_callbacks_get_the_concrete_key_exact_or_wildcard(two_sessions):
    a, b = two_sessions
    keys = Keys()
    got: dict[str, set[str]] = {"exact": set(), "wildcard": set()}
    exact = Subscriber(b, keys.robot_teleop_cmd("r1"), JointCommand, lambda m, k: got["exact"].add(k))
    wild = Subscriber(b, keys.robot_teleop_cmd("*"), JointCommand, lambda m, k: got["wildcard"].add(k))
    pubs = [Publisher(a, keys.robot_teleop_cmd(r), JointCommand) for r in ("r0", "r1")]
    eventually(lambda: [p.put(_cmd("r0", 0)) for p in pubs] and exact.stats.received and len(got["wildcard"]) == 2,
               10.0, "messages on both keys")
    assert got["exact"] == {keys.robot_teleop_cmd("r1")}
    assert got["wildcard"] == {keys.robot_teleop_cmd("r0"), keys.robot_teleop_cmd("r1")}
    assert wild.stats.rejected == exact.stats.rejected == 0
