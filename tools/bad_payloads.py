"""Malformed payloads for a topic: what a broken or hostile publisher could put on a key the services subscribe to.

``bad_payloads(example)`` takes one valid message of the topic's type and returns (case, bytes) pairs, each wrong
in one way the decoder must catch and name: bytes that are not msgpack, a truncated message, a message of another
schema, an unsupported version, a missing header / field, an extra field, NaN / Inf / a wrong shape in its arrays,
a negative sequence number. Seeded, so a run floods the same bytes every time.
"""

from __future__ import annotations

import copy

import numpy as np

from shared import codec
from shared.messages import JointCommand, Message


def _float_arrays(msg: Message) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in msg if isinstance(v, np.ndarray) and v.dtype.kind == "f"}


def bad_payloads(example: Message, seed: int = 0) -> list[tuple[str, bytes]]:
    """One malformed payload per case, built from ``example`` (a valid message of the topic's type)."""
    rng = np.random.default_rng(seed)
    good = codec.encode(example)
    wire = codec.to_wire(example)
    out: list[tuple[str, bytes]] = [
        ("random bytes", rng.integers(0, 256, 64, dtype=np.uint8).tobytes()),
        ("not msgpack", b"\xc1\xc1\xc1"),
        ("empty", b""),
        ("truncated", good[: len(good) // 2]),
        ("not a map", codec.packb([1, 2, 3])),
        ("nil header", codec.packb({"header": None})),
    ]

    def variant(case: str, edit) -> None:
        d = copy.deepcopy(wire)
        edit(d)
        out.append((case, codec.packb(d)))

    other = JointCommand if not isinstance(example, JointCommand) else None
    if other is not None:  # a valid message of another schema on this key
        out.append(("other schema", codec.encode(JointCommand.create(robot_id="x", q_target=np.zeros(24)))))
    variant("unknown version", lambda d: d["header"]["schema"].update(version=99))
    variant("missing header", lambda d: d.pop("header"))
    variant("negative seq", lambda d: d["header"].update(seq=-1))
    variant("extra field", lambda d: d.update(surprise=1))
    fields = [k for k in wire if k != "header"]
    variant(f"missing {fields[0]}", lambda d: d.pop(fields[0]))
    for name, arr in _float_arrays(example).items():
        nan = arr.copy()
        nan.flat[int(rng.integers(arr.size))] = np.nan
        variant(f"NaN in {name}", lambda d, v=nan, n=name: d.update({n: v}))
        variant(f"Inf in {name}", lambda d, n=name, a=arr: d.update({n: np.full_like(a, np.inf)}))
        variant(f"wrong shape of {name}", lambda d, n=name, a=arr: d.update({n: a.reshape(-1)[:-1].copy()}))
    return out


def flood_payloads(example: Message, n: int, seed: int = 0) -> list[tuple[str, bytes]]:
    """``n`` payloads cycling through the cases of ``bad_payloads`` (random bytes drawn afresh each time)."""
    cases = bad_payloads(example, seed)
    rng = np.random.default_rng(seed + 1)
    out = []
    for i in range(n):
        case, data = cases[i % len(cases)]
        if case == "random bytes":
            data = rng.integers(0, 256, int(rng.integers(1, 256)), dtype=np.uint8).tobytes()
        out.append((case, data))
    return out
