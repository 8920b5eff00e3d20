"""The decoder's fast path accepts and rejects exactly what the slow path (pydantic) does, and builds the same
message: every malformed payload, hand-picked edge cases, and a hypothesis fuzz of mutated wire maps."""

from __future__ import annotations

from typing import Annotated, Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel, ConfigDict, Field, field_validator

from shared import codec
from shared.codec_fast import Bail, compile_model
from shared.errors import DecodeError
from shared.arrays import SUSPECT, _all_finite, _finite
from shared.images import EncodedImage, ImageSet, _walk_jpeg, encode_pixels, image_header_shape
from shared.messages import MESSAGE_TYPES, ActionChunk, JointCommand, Message
from tests.shared.payloads import STRATEGIES, bad_payloads, example_messages, oversize_payload

# shared.arrays finds an Inf by a dot product with zeros and silences numpy's warning; pytest resets that filter
pytestmark = pytest.mark.filterwarnings("ignore:invalid value encountered in dot:RuntimeWarning")


def _outcome(fn) -> tuple:
    try:
        return ("ok", fn())
    except DecodeError as e:
        return ("rejected", e.field, str(e))
    except Exception as e:  # noqa: BLE001 -- whatever the slow path raises, the combined decoder must raise too
        return ("raised", type(e).__name__, str(e))


def assert_identical(a: Any, b: Any, path: str = "msg") -> None:
    """Same types, same field order and fields set, equal values (arrays: dtype, shape, bits, flags)."""
    assert type(a) is type(b), (path, type(a), type(b))
    if isinstance(a, BaseModel):
        assert list(vars(a)) == list(vars(b)), path
        assert a.model_fields_set == b.model_fields_set, path
        assert (a.__pydantic_extra__, a.__pydantic_private__) == (b.__pydantic_extra__, b.__pydantic_private__)
        for k in vars(a):
            assert_identical(vars(a)[k], vars(b)[k], f"{path}.{k}")
    elif isinstance(a, ImageSet):
        assert list(a._items) == list(b._items) and a._prefix == b._prefix, path
        for k in a._items:
            assert_identical(a._items[k], b._items[k], f"{path}.{k}")
    elif isinstance(a, EncodedImage):
        assert (a.data, a.format, a.shape) == (b.data, b.format, b.shape), path
    elif isinstance(a, np.ndarray):
        assert (a.dtype, a.shape, a.flags.writeable, a.flags.owndata) == (
            b.dtype, b.shape, b.flags.writeable, b.flags.owndata), path
        assert a.tobytes() == b.tobytes(), path
    elif isinstance(a, dict):
        assert list(a) == list(b), path
        for k in a:
            assert_identical(a[k], b[k], f"{path}[{k!r}]")
    else:
        assert repr(a) == repr(b), path  # repr: -0.0 is not 0.0


def assert_same_verdict(payload: bytes, expected: type[Message] | None) -> tuple[tuple, bool]:
    """The combined decoder (fast, falling back to slow) agrees with the slow path alone; the fast path alone
    accepts nothing the slow path rejects. Returns the slow path's outcome and whether the fast path accepted."""
    slow = _outcome(lambda: codec.validate(codec.unpack(payload), expected))
    both = _outcome(lambda: codec.decode(payload, expected))
    assert slow[0] == both[0], (slow, both)
    if slow[0] == "ok":
        assert_identical(slow[1], both[1])
    else:
        assert slow[1:] == both[1:]
    cls = expected or (type(slow[1]) if slow[0] == "ok" else None)
    fast = None
    if cls is not None:
        try:
            fast = codec.fast_path(cls)(codec.unpack_plain(payload))
        except (DecodeError, Bail):
            pass
    if fast is not None:
        assert slow[0] == "ok", f"the fast path accepted what the slow path rejects: {slow}"
        assert_identical(slow[1], fast)
    return slow, fast is not None


def test_every_message_type_has_a_fast_path_and_takes_it():
    for cls in MESSAGE_TYPES.values():
        assert codec.fast_path(cls) is not None, cls.__name__
    for msg in example_messages():
        for image_format in ("jpeg", "png", "raw"):
            payload = codec.encode(msg, image_format=image_format)
            fast = codec.fast_path(type(msg))(codec.unpack_plain(payload))  # no Bail
            assert_identical(codec.validate(codec.unpack(payload), type(msg)), fast)


@pytest.mark.parametrize("case,payload,field", bad_payloads(), ids=[c[0] for c in bad_payloads()])
def test_every_malformed_payload_gets_the_slow_paths_verdict(case, payload, field):
    verdict, _ = assert_same_verdict(payload, ActionChunk)
    assert verdict[:2] == ("rejected", field)


def test_oversize_payload_same_verdict():
    limits = codec.Limits(max_payload_bytes=50_000)
    with pytest.raises(DecodeError, match="^payload: larger"):
        codec.decode(oversize_payload(50_000), ActionChunk, limits)
    small = codec.Limits(max_array_bytes=1000)  # a fast path compiled for other limits keeps them
    payload = codec.encode(example_messages()[1])
    with pytest.raises(DecodeError, match="^actions: ndarray larger than 1000 bytes"):
        codec.decode(payload, ActionChunk, small)
    assert_identical(codec.decode(payload, ActionChunk), codec.validate(codec.unpack(payload), ActionChunk))


def _wire(msg: Message, image_format: str = "jpeg") -> dict:
    return msgpack.unpackb(codec.encode(msg, image_format=image_format), raw=False, strict_map_key=False)


def _nd(a: np.ndarray, changes: dict | None = None) -> dict:
    return {**codec.pack_ndarray(a), **(changes or {})}


OBS, CHUNK = example_messages()[0], example_messages()[1]
EDGES = [  # (case, message, edit of its wire map); each must get the slow path's verdict, whichever it is
    ("an int for a float (converted)", CHUNK, lambda d: d.update(dt=1)),
    ("a bool for an int", CHUNK, lambda d: d["header"].update(seq=True)),
    ("a float for an int", CHUNK, lambda d: d.update(obs_seq=1.0)),
    ("NaN dt", CHUNK, lambda d: d.update(dt=float("nan"))),
    ("-0.0 dt", CHUNK, lambda d: d.update(dt=-0.0)),
    ("bytes for a str", CHUNK, lambda d: d.update(policy_id=b"p")),
    ("id with a trailing newline", CHUNK, lambda d: d.update(robot_id="r0\n")),
    ("id of 65 chars", CHUNK, lambda d: d.update(robot_id="r" * 65)),
    ("header.schema by its python name", CHUNK, lambda d: d["header"].update(schema_=d["header"].pop("schema"))),
    ("both schema and schema_", CHUNK, lambda d: d["header"].update(schema_=d["header"]["schema"])),
    ("a defaulted field left out", CHUNK, lambda d: d.pop("policy_id")),
    ("seq of 2**63", CHUNK, lambda d: d["header"].update(seq=1 << 63)),
    ("float64 actions (cast)", CHUNK, lambda d: d.update(actions=_nd(np.zeros((50, 24))))),
    ("big-endian actions", CHUNK, lambda d: d.update(actions=_nd(np.zeros((5, 24), np.float32), {b"dtype": ">f4"}))),
    ("dtype as bytes", CHUNK, lambda d: d.update(actions=_nd(np.zeros((5, 24), np.float32), {b"dtype": b"<f4"}))),
    ("float dims", CHUNK, lambda d: d.update(actions=_nd(np.zeros((5, 24), np.float32), {b"shape": [5.0, 24]}))),
    ("bool dims", CHUNK, lambda d: d.update(actions=_nd(np.zeros((1, 24), np.float32), {b"shape": [True, 24]}))),
    ("1025-step chunk", CHUNK, lambda d: d.update(actions=_nd(np.zeros((1025, 24), np.float32)))),
    ("huge values (dot overflows)", CHUNK, lambda d: d.update(actions=_nd(np.full((3, 24), 3e38, np.float32)))),
    ("actions as nested lists", CHUNK, lambda d: d.update(actions=np.zeros((2, 24)).tolist())),
    ("str-keyed ndarray look-alike", CHUNK,
     lambda d: d.update(actions={k.decode(): v for k, v in d["actions"].items()})),
    ("openpi numpy scalar seq", CHUNK,
     lambda d: d["header"].update(seq={b"__npgeneric__": True, b"data": 3, b"dtype": "<i8"})),
    ("q as float64 (cast)", OBS, lambda d: d.update(q=_nd(np.zeros(24)))),
    ("q with Inf", OBS, lambda d: d.update(q=_nd(np.full(24, np.inf, np.float32)))),
    ("q with one NaN", OBS, lambda d: d.update(q=_nd(np.r_[np.zeros(23), np.nan].astype(np.float32)))),
    ("q with huge finite values", OBS, lambda d: d.update(q=_nd(np.full(24, -3.4e38, np.float32)))),
    ("q with a float dim", OBS, lambda d: d.update(q=_nd(np.zeros(24, np.float32), {b"shape": [24.0]}))),
    ("q of 23 values", OBS, lambda d: d.update(q=_nd(np.zeros(23, np.float32)))),
    ("q without the marker", OBS, lambda d: d["q"].pop(b"__ndarray__")),
    ("image map that is also an ndarray map", OBS,
     lambda d: d["images"]["top"].update(_nd(np.zeros((24, 32, 3), np.uint8)))),
    ("image format as bytes", OBS, lambda d: d["images"]["top"].update({b"__image__": b"jpeg"})),
    ("image shape as floats", OBS, lambda d: d["images"]["top"].update({b"shape": [24.0, 32, 3]})),
    ("image channels as a float", OBS, lambda d: d["images"]["top"].update({b"shape": [24, 32, 3.0]})),
    ("image shape as a tuple-like map", OBS, lambda d: d["images"]["top"].update({b"shape": {"0": 24}})),
    ("image data as str", OBS, lambda d: d["images"]["top"].update({b"data": "jpeg"})),
    ("image format png for jpeg bytes", OBS, lambda d: d["images"]["top"].update({b"__image__": "png"})),
    ("image height off by one", OBS, lambda d: d["images"]["top"].update({b"shape": [25, 32, 3]})),
    ("camera id with a slash", OBS, lambda d: d["images"].update({"a/b": d["images"].pop("top")})),
    ("nine cameras", OBS, lambda d: d["images"].update({f"c{i}": d["images"]["top"] for i in range(9)})),
    ("images as a list", OBS, lambda d: d.update(images=list(d["images"].values()))),
    ("unknown mode", OBS, lambda d: d.update(mode="dancing")),
]


@pytest.mark.parametrize("case,msg,edit", EDGES, ids=[c[0] for c in EDGES])
@pytest.mark.parametrize("expected", ["typed", "by schema"])
def test_edge_cases_get_the_slow_paths_verdict(case, msg, edit, expected):
    d = _wire(msg)
    edit(d)
    assert_same_verdict(msgpack.packb(d, use_bin_type=True), type(msg) if expected == "typed" else None)


def _paths(obj: Any, out: list, parent: Any = None, key: Any = None) -> list:
    """Every (container, key) in a wire tree, the containers themselves included (parent None for the top)."""
    out.append((parent, key))
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        _paths(v, out, obj, k)
    return out


leaf = st.one_of(
    st.none(), st.booleans(), st.integers(-(1 << 63), (1 << 64) - 1), st.integers(-3, 70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=70), st.binary(max_size=40),
    st.sampled_from(["", "r0\n", "a/b", "x" * 65, "jpeg", "png", "<f4", "<f8", ">f4", "|u1", "idle", "schema_",
                     "ew2d.Observation", "ew2d.ActionChunk", b"__ndarray__", b"__image__", b"data", b"shape"]),
    st.lists(st.integers(-2, 60), max_size=3),
)
values = st.recursive(leaf, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
    st.text(max_size=8) | st.sampled_from([b"__ndarray__", b"dtype", b"shape", b"data"]), inner, max_size=3),
    max_leaves=6)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_mutated_wire_maps_get_the_slow_paths_verdict(data):
    msg_type = data.draw(st.sampled_from(list(STRATEGIES)))
    d = _wire(data.draw(STRATEGIES[msg_type]), data.draw(st.sampled_from(["jpeg", "png", "raw"])))
    for _ in range(data.draw(st.integers(0, 3))):
        parent, key = data.draw(st.sampled_from(_paths(d, [])[1:]))
        op = data.draw(st.sampled_from(["replace", "delete", "add", "nudge"]))
        if op == "replace" or (op == "delete" and isinstance(parent, list)):
            parent[key] = data.draw(values)
        elif op == "delete":
            del parent[key]
        elif op == "add" and isinstance(parent, dict):
            parent[data.draw(st.text(max_size=8) | st.sampled_from(list(parent)) | st.binary(max_size=4))] = \
                data.draw(values)
        elif op == "nudge":  # a near miss: one more or less, another type of the same value
            v = parent[key]
            parent[key] = data.draw(st.sampled_from(
                [v + 1, v - 1, float(v), bool(v)] if type(v) is int else [int(v), -v] if type(v) is float
                else [v + "x", v.encode(), v[:-1]] if type(v) is str and v else [v[:-1], v + b"\0"] if
                type(v) is bytes and v else [v]))
    try:
        payload = msgpack.packb(d, use_bin_type=True)
    except (TypeError, ValueError, OverflowError):
        return  # not packable (an unhashable key, an int out of range)
    verdict, fast = assert_same_verdict(payload, data.draw(st.sampled_from([msg_type, None])))
    event(f"slow path: {verdict[0]}, fast path: {'accepted' if fast else 'bailed'}")


def test_unknown_constructs_get_no_fast_path():
    class Wrapped(BaseModel):
        model_config = ConfigDict(extra="forbid")
        x: int

        @field_validator("x", mode="wrap")
        @classmethod
        def _w(cls, v, handler):
            return handler(v)

    class Multiple(BaseModel):
        model_config = ConfigDict(extra="forbid")
        x: Annotated[int, Field(multiple_of=2)]

    class Ignoring(BaseModel):  # extra="ignore" drops unknown keys: not one of ours
        x: int

    for cls in (Wrapped, Multiple, Ignoring):
        assert compile_model(cls, codec.DEFAULT_LIMITS) is None, cls.__name__
    assert compile_model(JointCommand, codec.DEFAULT_LIMITS) is not None


def test_jpeg_header_memo_gives_what_the_walk_gives():
    data = encode_pixels(np.zeros((24, 32, 3), np.uint8), "jpeg")
    head, end = _walk_jpeg(data)
    assert head == (24, 32, 3) and image_header_shape(data, "jpeg") == head  # now remembered
    assert image_header_shape(data[:end] + b"other body", "jpeg") == head  # the bytes up to `end` decide it
    assert image_header_shape(data[:end - 1], "jpeg") is None  # shorter than the header: walked, not found
    other = encode_pixels(np.zeros((20, 30, 3), np.uint8), "jpeg")
    assert image_header_shape(other, "jpeg") == (20, 30, 3)
    assert image_header_shape(bytearray(other), "jpeg") == (20, 30, 3)


@pytest.mark.parametrize("dtype", ["<f2", "<f4", "<f8"])
def test_finiteness_by_exponent_bytes_matches_isfinite(dtype):
    """The byte scan flags every non-finite value (and a few huge finite ones, which are then tested exactly)."""
    n = np.dtype(dtype).itemsize
    every = np.arange(1 << 16, dtype=np.uint16).view(np.float16) if n == 2 else None
    if every is not None:  # all float16 values: flagged whenever not finite
        flagged = np.frombuffer(SUSPECT[2], np.uint8)[every.view(np.uint8)[1::2]] == 1
        assert (flagged == ~np.isfinite(every)).all()  # float16: its whole exponent is in the last byte
    rng = np.random.default_rng(1)
    info = np.finfo(dtype)
    for size in (1, 3, 24, 128, 129, 1200):
        a = rng.uniform(-1e3, 1e3, size).astype(dtype)
        assert _finite(a.tobytes(), a)
        for big in (info.max, -info.max, info.max / 2):
            b = a.copy()
            b[size // 2] = big
            assert _finite(b.tobytes(), b)
        for bad in (np.nan, np.inf, -np.inf, -np.nan):
            b = a.copy()
            b[size - 1] = bad
            assert not _finite(b.tobytes(), b), (size, bad)


@pytest.mark.parametrize("dtype", ["<f2", "<f4", "<f8"])
def test_finiteness_by_dot_product_matches_isfinite(dtype):
    rng = np.random.default_rng(0)
    info = np.finfo(dtype)
    for n in (0, 1, 24, 1200, (1 << 16) + 1):
        a = rng.uniform(-1, 1, n).astype(dtype)
        assert _all_finite(a)
        if n:
            a[n // 2] = info.max  # huge but finite: a sum of squares would overflow, x * 0 does not
            assert _all_finite(a) and _all_finite(-a)
            for bad in (np.nan, np.inf, -np.inf):
                b = a.copy()
                b[n - 1] = bad
                assert not _all_finite(b), (n, bad)
                assert not _all_finite(b.reshape(1, -1))
