"""Codec: round trips of every message type (hypothesis), JPEG images, openpi-style arrays, and rejections."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared import codec
from shared.errors import DecodeError
from shared.messages import ActionChunk, HandInput, JointCommand, Observation
from tests.shared.payloads import STRATEGIES, assert_same, bad_payloads, example_messages, oversize_payload

# shared.arrays finds an Inf by a dot product with zeros and silences numpy's warning; pytest resets that filter
pytestmark = pytest.mark.filterwarnings("ignore:invalid value encountered in dot:RuntimeWarning")


@pytest.mark.parametrize("msg_type", list(STRATEGIES), ids=lambda t: t.__name__)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_every_message_type_round_trips_exactly(msg_type, data):
    msg = data.draw(STRATEGIES[msg_type])
    out = codec.decode(codec.encode(msg, image_format="raw"), msg_type)
    assert_same(msg, out)
    assert_same(msg, codec.decode(codec.encode(msg, image_format="png")))  # lossless image path, dispatch by schema


def test_jpeg_images_round_trip_close_and_smaller():
    yy, xx = np.mgrid[0:240, 0:320]
    img = np.stack([xx * 255 // 320, yy * 255 // 240, (xx + yy) * 255 // 560], -1).astype(np.uint8)
    msg = example_messages()[0].model_copy(update={"images": {"top": img}})
    jpeg, raw = codec.encode(msg), codec.encode(msg, image_format="raw")
    out = codec.decode(jpeg, Observation)
    assert out.images["top"].shape == img.shape and out.images["top"].dtype == np.uint8
    assert np.abs(out.images["top"].astype(int) - img).mean() < 2.0
    assert len(jpeg) < len(raw) / 5


def test_arrays_use_the_openpi_ndarray_convention():
    msg = example_messages()[1]
    raw = msgpack.unpackb(codec.encode(msg), raw=False, strict_map_key=False)
    arr = raw["actions"]
    assert arr[b"__ndarray__"] is True and arr[b"dtype"] == "<f4" and arr[b"shape"] == [50, 24]
    # an openpi-client style decoder (np.ndarray over the buffer) reads it back
    back = np.ndarray(buffer=arr[b"data"], dtype=np.dtype(arr[b"dtype"]), shape=arr[b"shape"])
    np.testing.assert_array_equal(back, msg.actions)
    # markers are bin keys only: a str-keyed look-alike is a plain map (and fails as "not an array")
    raw["actions"] = {"__ndarray__": True, "data": arr[b"data"], "dtype": "<f4", "shape": [50, 24]}
    with pytest.raises(DecodeError, match="^actions: .*expected an array"):
        codec.decode(msgpack.packb(raw, use_bin_type=True), ActionChunk)


@pytest.mark.parametrize("case,payload,field", bad_payloads(), ids=[c[0] for c in bad_payloads()])
def test_malformed_payloads_are_rejected_naming_the_field(case, payload, field):
    with pytest.raises(DecodeError) as e:
        codec.decode(payload, ActionChunk)
    assert e.value.field == field, str(e.value)
    assert str(e.value).startswith(field + ":")


def test_oversize_payload_is_rejected_before_parsing():
    limits = codec.Limits(max_payload_bytes=50_000)
    with pytest.raises(DecodeError, match=r"payload: larger than the limit of 50000 bytes"):
        codec.decode(oversize_payload(50_000), ActionChunk, limits)


def test_nan_in_state_and_bad_image_are_named():
    obs = example_messages()[0]
    wire = codec.to_wire(obs)
    wire["q"] = np.full(24, np.nan, np.float32)
    with pytest.raises(DecodeError, match=r"^q: .*NaN"):
        codec.validate(codec.unpack(msgpack.packb(wire, default=codec._default, use_bin_type=True)))
    wire = codec.to_wire(obs)
    wire["images"]["top"][b"data"] = b"not a jpeg"
    with pytest.raises(DecodeError) as e:
        codec.decode(msgpack.packb(wire, default=codec._default, use_bin_type=True))
    assert e.value.field == "images.top"
    wire = codec.to_wire(obs, image_format="raw")
    wire["images"]["top"] = np.zeros((4, 4, 3), np.float32)  # float image
    with pytest.raises(DecodeError) as e:
        codec.decode(msgpack.packb(wire, default=codec._default, use_bin_type=True))
    assert e.value.field == "images.top"


def test_wrong_expected_type_is_rejected():
    with pytest.raises(DecodeError, match="header.schema.name: expected ew2d.Observation"):
        codec.decode(codec.encode(example_messages()[2]), Observation)


def test_messages_refuse_bad_values_at_construction():
    with pytest.raises(ValueError, match="q_target"):
        JointCommand.create(robot_id="r0", q_target=np.zeros(23))
    with pytest.raises(ValueError, match="quaternion"):
        HandInput(pos=[0, 0, 0], quat_wxyz=[0, 0, 0, 0])
    with pytest.raises(ValueError, match="header.schema.name"):
        JointCommand(header=Observation.header_for(), robot_id="r0", q_target=np.zeros(24))


def _smooth(h=48, w=64):
    yy, xx = np.mgrid[0:h, 0:w]
    return np.stack([xx * 4, yy * 5, xx + yy], -1).astype(np.uint8)


def test_decoded_images_stay_compressed_and_pass_through_byte_for_byte():
    obs = example_messages()[0].model_copy(update={"images": {"top": _smooth()}})
    wire1 = codec.encode(obs)
    out = codec.decode(wire1, Observation)
    enc = out.images.encoded("top")
    assert enc is not None and enc.format == "jpeg" and enc._pixels is None  # nothing decoded yet
    assert codec.encode(out) == wire1  # forwarded with the same JPEG bytes: no second lossy encode
    assert out.images["top"].shape == (48, 64, 3) and enc._pixels is not None
    again = Observation.create(robot_id="r1", q=out.q, dq=out.dq, last_command=out.q, images=out.images)
    assert again.images.encoded("top") is enc  # building a new message from it keeps the encoded form
    with pytest.raises(TypeError):
        out.images["top"] = _smooth()  # read-only mapping


def test_decoded_arrays_are_read_only_views_of_the_payload():
    msg = example_messages()[0]
    for out in (codec.decode(codec.encode(msg), Observation),  # the fast path
                codec.validate(codec.unpack(codec.encode(msg)), Observation)):  # and the slow one
        for a in (out.q, out.dq, out.last_command):
            base = a.base
            while isinstance(base, np.ndarray):
                base = base.base
            assert not a.flags.writeable and not a.flags.owndata and isinstance(base, bytes)
        with pytest.raises(ValueError, match="read-only"):
            out.q[0] = 1.0
        copy = np.array(out.q)  # a writable copy for whoever needs one
        copy[0] = 1.0
        np.testing.assert_array_equal(out.q, msg.q)


def test_image_header_must_match_the_declared_shape_and_a_bad_body_fails_on_access():
    obs = example_messages()[0].model_copy(update={"images": {"top": _smooth()}})
    wire = codec.to_wire(obs)
    wire["images"]["top"][b"shape"] = [48, 65, 3]
    with pytest.raises(DecodeError, match=r"^images.top: jpeg header says 48x64x3"):
        codec.decode(msgpack.packb(wire, default=codec._default, use_bin_type=True))
    wire = codec.to_wire(obs)
    data = wire["images"]["top"][b"data"]
    wire["images"]["top"][b"data"] = data[: data.index(b"\xff\xda")] + b"\xff\xd9"  # headers, no scan data
    out = codec.decode(msgpack.packb(wire, default=codec._default, use_bin_type=True))  # header is fine
    with pytest.raises(DecodeError) as e:
        out.images["top"]
    assert e.value.field == "images.top" and "not a decodable image" in str(e.value)


def test_openpi_client_packer_output_is_readable():
    from openpi_client import msgpack_numpy

    msg = example_messages()[2]
    d = codec.to_wire(msg)
    d["header"]["seq"] = np.int64(3)  # numpy scalars travel as __npgeneric__ maps in openpi's packer
    out = codec.decode(msgpack_numpy.packb(d), JointCommand)
    assert out.header.seq == 3
    np.testing.assert_array_equal(out.q_target, msg.q_target)
    back = msgpack_numpy.unpackb(codec.encode(msg))  # and openpi's unpacker reads ours
    np.testing.assert_array_equal(back["q_target"], msg.q_target)
