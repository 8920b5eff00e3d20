"""OperatorPacket: the one sample type every source delivers; construction names the bad field, messages
round-trip (seq, device stamp, stream in the header), sides feed the retargeter."""

from __future__ import annotations

import numpy as np
import pytest

from services.teleop.packet import OperatorPacket, SidePacket, packet_from_message
from shared import codec
from shared.errors import DecodeError
from shared.messages import OperatorInput
from tests.teleop.helpers import MS, T0, packet, side


def test_a_packet_round_trips_through_an_operator_input_message():
    p = packet(7, T0, T0 - 3 * MS, left=side((0.1, 0.2, 0.3), (0.0, 1.0, 0.0, 0.0), fingers=[0.5, 1.0], name="left"),
               buttons={"engage": True, "trigger": 0.25}, stream="quest-abc")
    wire = codec.decode(codec.encode(p.to_message()), OperatorInput)
    assert (wire.header.seq, wire.header.stamp_ns, wire.header.source) == (7, T0 - 3 * MS, "quest-abc")
    back = packet_from_message(wire, arrival_ns=T0 + MS)
    assert (back.seq, back.device_ns, back.arrival_ns, back.stream, back.transport) == (
        7, T0 - 3 * MS, T0 + MS, "quest-abc", "zenoh")
    np.testing.assert_array_equal(back.left.position, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(back.left.quat_wxyz, [0.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(back.left.fingers, [0.5, 1.0])
    assert dict(back.buttons) == {"engage": 1.0, "trigger": 0.25}
    inputs = back.side_inputs()
    np.testing.assert_allclose(inputs["left"].rotation, np.diag([1.0, -1.0, -1.0]), atol=1e-15)  # 180 deg about x
    assert inputs["right"].tracked


def test_a_nearly_unit_quaternion_is_normalised_and_the_arrays_are_read_only():
    s = SidePacket([0, 0, 0], [1.004, 0.0, 0.0, 0.0], side="left")
    np.testing.assert_array_equal(s.quat_wxyz, [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        s.position[0] = 1.0


@pytest.mark.parametrize("kwargs, field", [
    ({"position": [0.0, 0.0]}, "left.pos: expected 3 numbers"),
    ({"position": [0.0, np.nan, 0.0]}, "left.pos: contains NaN"),
    ({"quat_wxyz": [0.5, 0.0, 0.0, 0.0]}, r"left.quat_wxyz: must be unit length \(norm 0.5"),
    ({"quat_wxyz": [1.0, 0.0, 0.0]}, "left.quat_wxyz: expected 4 numbers"),
    ({"fingers": np.zeros(33)}, r"left.fingers: expected 1..32 numbers"),
    ({"fingers": [np.inf]}, "left.fingers: contains NaN or inf"),
    ({"tracked": "yes"}, "left.tracked: expected true or false"),
    ({"position": "abc"}, "left.pos: expected a list of numbers"),
])
def test_a_bad_side_names_its_field(kwargs, field):
    args = {"position": [0.0, 0.0, 0.0], **kwargs}
    with pytest.raises(DecodeError, match=field):
        SidePacket(side="left", **args)


@pytest.mark.parametrize("change, field", [
    ({"operator_id": "op 1"}, "operator_id: must match"),
    ({"seq": -1}, r"seq: expected an integer in \[0, 2\^63\)"),
    ({"seq": 1.5}, "seq: expected an integer"),
    ({"device_ns": 1 << 63}, "device_ns: expected an integer"),
    ({"buttons": {"b": float("nan")}}, "buttons.b: expected a finite number"),
    ({"buttons": {f"b{i}": 0.0 for i in range(33)}}, "buttons: at most 32"),
    ({"stream": "x" * 129}, "stream: expected a string of at most 128"),
])
def test_a_bad_packet_names_its_field(change, field):
    good = packet(1, T0)
    args = {k: getattr(good, k) for k in ("operator_id", "seq", "device_ns", "arrival_ns", "left", "right",
                                          "buttons", "transport", "stream")}
    with pytest.raises(DecodeError, match=field):
        OperatorPacket(**{**args, **change})
