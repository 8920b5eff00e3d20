"""Example messages of every type, hypothesis strategies for them, and malformed payloads, shared by the codec and
bus tests."""

from __future__ import annotations

from collections.abc import Mapping

import msgpack
import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shared import codec
from shared.messages import (
    ActionChunk, HandInput, JointCommand, Message, Observation, OperatorInput, RobotStatus, SafetyFlags,
    TakeoverEvent,
)

finite = st.floats(-1e6, 1e6, allow_nan=False, width=32)
vec24 = hnp.arrays(np.float32, 24, elements=finite)
ids = st.from_regex(r"[A-Za-z0-9_.\-]{1,64}", fullmatch=True)
text = st.text(max_size=200)
u63 = st.integers(0, (1 << 63) - 1)
images = st.dictionaries(st.sampled_from(["top", "wrist_left", "wrist_right"]),
                         hnp.arrays(np.uint8, st.tuples(st.integers(1, 12), st.integers(1, 12), st.just(3))),
                         max_size=3)
header_kw = dict(seq=u63, stamp_ns=u63, source=st.text(max_size=128))


def _quat():
    return hnp.arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False)).filter(
        lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q))


hands = st.builds(HandInput, pos=hnp.arrays(np.float64, 3, elements=st.floats(-10, 10, allow_nan=False)),
                  quat_wxyz=_quat(), tracked=st.booleans(),
                  fingers=hnp.arrays(np.float32, st.integers(1, 32), elements=st.floats(0, 1, width=32)))

STRATEGIES = {
    Observation: st.builds(Observation.create, robot_id=ids, step=st.integers(0, 1 << 40), q=vec24, dq=vec24,
                           last_command=vec24, images=images, instruction=st.text(max_size=300),
                           mode=st.sampled_from(["idle", "policy", "teleop", "hold", "stopped"]), **header_kw),
    ActionChunk: st.builds(ActionChunk.create, robot_id=ids, obs_seq=u63, obs_stamp_ns=u63,
                           actions=hnp.arrays(np.float32, st.tuples(st.integers(1, 64), st.just(24)), elements=finite),
                           dt=st.floats(1e-3, 1.0), policy_id=text, **header_kw),
    JointCommand: st.builds(JointCommand.create, robot_id=ids, q_target=vec24, **header_kw),
    TakeoverEvent: st.builds(TakeoverEvent.create, robot_id=ids,
                             kind=st.sampled_from(["request", "engaged", "released", "rejected"]), reason=text,
                             operator_id=st.text(max_size=64), **header_kw),
    OperatorInput: st.builds(OperatorInput.create, operator_id=ids, left=hands, right=hands,
                             buttons=st.dictionaries(st.text(max_size=32), st.floats(-1, 1), max_size=8), **header_kw),
    RobotStatus: st.builds(RobotStatus.create, robot_id=ids,
                           mode=st.sampled_from(["idle", "policy", "teleop", "hold", "stopped"]), tick=u63,
                           active_chunk_seq=st.none() | u63, safety=st.builds(SafetyFlags),
                           counters=st.dictionaries(st.text(max_size=64), u63, max_size=8), **header_kw),
}


def example_messages(seed: int = 0) -> list[Message]:
    rng = np.random.default_rng(seed)
    v = lambda: rng.uniform(-1, 1, 24)  # noqa: E731
    img = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    hand = lambda: HandInput(pos=rng.normal(size=3), quat_wxyz=[1, 0, 0, 0], fingers=rng.uniform(0, 1, 6))  # noqa
    return [
        Observation.create(seq=1, source="test", robot_id="r0", step=7, q=v(), dq=v(), last_command=v(),
                           images={"top": img, "wrist_left": img[::-1].copy()}, instruction="open the box",
                           mode="policy"),
        ActionChunk.create(seq=2, source="test", robot_id="r0", obs_seq=1, obs_stamp_ns=123, actions=rng.normal(size=(50, 24)),
                           policy_id="p"),
        JointCommand.create(seq=3, source="test", robot_id="r0", q_target=v()),
        TakeoverEvent.create(seq=4, source="test", robot_id="r0", kind="engaged", reason="ok", operator_id="op"),
        OperatorInput.create(seq=5, source="test", operator_id="op", left=hand(), right=hand(),
                             buttons={"trigger": 0.5, "a": 1.0}),
        RobotStatus.create(seq=6, source="test", robot_id="r0", mode="hold", tick=9, active_chunk_seq=2,
                           safety=SafetyFlags(watchdog_hold=True), counters={"ticks": 9}),
    ]


def assert_same(a, b) -> None:
    """Deep equality of messages / dumps with exact array comparison."""
    if isinstance(a, Message):
        assert type(a) is type(b)
        a, b = a.model_dump(by_alias=True), b.model_dump(by_alias=True)
    if isinstance(a, Mapping):
        assert isinstance(b, Mapping) and set(a) == set(b), (list(a), list(b))
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b, (a, b)


def _chunk_wire() -> dict:
    msg = ActionChunk.create(robot_id="r0", obs_seq=1, obs_stamp_ns=1, actions=np.zeros((50, 24)))
    return codec.to_wire(msg)


def _packb(d: dict) -> bytes:
    return msgpack.packb(d, default=codec._default, use_bin_type=True)


def _nd(data: bytes, dtype: str, shape: list) -> dict:
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}


def bad_payloads() -> list[tuple[str, bytes, str]]:
    """(case, payload, field the error must name). Each is an ActionChunk gone wrong in one way."""
    good = codec.encode(ActionChunk.create(robot_id="r0", obs_seq=1, obs_stamp_ns=1, actions=np.zeros((50, 24))))
    cases: list[tuple[str, bytes, str]] = [
        ("truncated", good[: len(good) // 2], "payload"),
        ("not msgpack", b"\xc1\xc1\xc1", "payload"),
        ("empty", b"", "payload"),
        ("not a map", _packb([1, 2, 3]), "payload"),
    ]

    def variant(name: str, field: str, edit) -> None:
        d = _chunk_wire()
        edit(d)
        cases.append((name, _packb(d), field))

    variant("wrong dtype (complex)", "actions", lambda d: d.update(actions=_nd(b"\0" * 50 * 24 * 8, "<c8", [50, 24])))
    variant("wrong dtype (object)", "actions", lambda d: d.update(actions=_nd(b"\0" * 8, "|O", [1])))
    variant("wrong shape", "actions", lambda d: d.update(actions=np.zeros((50, 23), np.float32)))
    variant("empty chunk", "actions", lambda d: d.update(actions=np.zeros((0, 24), np.float32)))
    variant("data/shape mismatch", "actions", lambda d: d.update(actions=_nd(b"\0" * 12, "<f4", [50, 24])))
    nan = np.zeros((50, 24), np.float32)
    nan[3, 4] = np.nan
    variant("NaN", "actions", lambda d: d.update(actions=nan))
    variant("Inf", "actions", lambda d: d.update(actions=np.full((50, 24), np.inf, np.float32)))
    variant("unknown schema", "header.schema.name", lambda d: d["header"]["schema"].update(name="ew2d.Nope"))
    variant("unknown version", "header.schema.version", lambda d: d["header"]["schema"].update(version=99))
    variant("missing header", "header", lambda d: d.pop("header"))
    variant("missing field", "obs_seq", lambda d: d.pop("obs_seq"))
    variant("negative seq", "header.seq", lambda d: d["header"].update(seq=-1))
    variant("bad robot id", "robot_id", lambda d: d.update(robot_id="a/b"))
    variant("extra field", "surprise", lambda d: d.update(surprise=1))
    return cases


def oversize_payload(limit: int) -> bytes:
    """A well-formed ActionChunk (1024 x 24) of more than ``limit`` bytes, rejected for its size alone."""
    data = codec.encode(ActionChunk.create(robot_id="r0", obs_seq=1, obs_stamp_ns=1, actions=np.zeros((1024, 24))))
    assert len(data) > limit, "raise the horizon or lower the limit"
    return data
