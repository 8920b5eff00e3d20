"""``OperatorPacket``: one operator sample as every input source delivers it (transport-free).

A packet carries, per side, the controller pose (position [m] + unit quaternion w, x, y, z) in the operator's
tracking frame, the tracked flag and the finger signals b^finger; the buttons; the sender's sequence number and
the device timestamp (the sender's clock, any epoch); the stream (one sender session: a websocket connection, an
app run; a new stream may restart seq and device clock); and the arrival time (the receiver's clock, stamped by
the source when the sample arrived). The Zenoh source reads ``OperatorInput`` (``header.seq`` / ``header.stamp_ns``),
the websocket bridge its JSON / msgpack frames, the synthetic operator makes them; ``InputHygiene`` judges them.

Construction validates (shape, finiteness, unit quaternion, ranges) and raises a ``DecodeError`` (a ValueError)
naming the field, e.g. ``right.quat_wxyz: must be unit length (norm 0.5)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from services.teleop.poses import MAX_FINGER_SIGNALS, SideInput, quat_to_matrix
from shared.action_layout import SIDES
from shared.errors import DecodeError
from shared.kit.types import ID_RE
from shared.messages import HandInput, OperatorInput

QUAT_NORM_TOL = 1e-2  # |norm - 1| above this is not a unit quaternion (rounded floats from a headset pass)
MAX_BUTTONS = 32
MAX_BUTTON_NAME = 32
MAX_STAMP = 1 << 63
MAX_STREAM = 128  # as Header.source
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _vector(value, n: int | None, where: str, lo: int = 1, hi: int = MAX_FINGER_SIGNALS) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise DecodeError(where, "expected a list of numbers", value) from None
    if a.ndim != 1 or (n is not None and a.shape[0] != n) or (n is None and not lo <= a.shape[0] <= hi):
        want = f"{n}" if n is not None else f"{lo}..{hi}"
        raise DecodeError(where, f"expected {want} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DecodeError(where, "contains NaN or inf")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class SidePacket:
    """One side: controller position x^c [m], orientation (w, x, y, z), tracked flag, finger signals."""

    position: np.ndarray
    quat_wxyz: np.ndarray = field(default_factory=lambda: _IDENTITY.copy())
    tracked: bool = True
    fingers: np.ndarray = field(default_factory=lambda: np.zeros(6))
    side: str = "side"  # only for error messages: "left.position: ..."

    def __post_init__(self):
        s = self.side
        object.__setattr__(self, "position", _vector(self.position, 3, f"{s}.pos"))
        q = _vector(self.quat_wxyz, 4, f"{s}.quat_wxyz")
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise DecodeError(f"{s}.quat_wxyz", f"must be unit length (norm {norm:.4g}, tolerance {QUAT_NORM_TOL})")
        if norm != 1.0:
            q = q / norm
            q.setflags(write=False)
        object.__setattr__(self, "quat_wxyz", q)
        if not isinstance(self.tracked, (bool, np.bool_)):
            raise DecodeError(f"{s}.tracked", "expected true or false", self.tracked)
        object.__setattr__(self, "tracked", bool(self.tracked))
        object.__setattr__(self, "fingers", _vector(self.fingers, None, f"{s}.fingers"))

    @property
    def rotation(self) -> np.ndarray:
        return quat_to_matrix(self.quat_wxyz)

    def side_input(self) -> SideInput:
        """What the retargeter reads (``poses.SideInput``)."""
        return SideInput(self.position, self.rotation, self.fingers, self.tracked)


@dataclass(frozen=True, eq=False)
class OperatorPacket:
    operator_id: str
    seq: int  # the sender's sequence number, increasing by one per sample
    device_ns: int  # when the device sampled it, the device's clock [ns]
    arrival_ns: int  # when it arrived, the receiver's clock [ns] (the source's ``now_ns``)
    left: SidePacket
    right: SidePacket
    buttons: Mapping[str, float] = field(default_factory=dict)
    transport: str = ""  # "zenoh" | "bridge" | "synthetic" ...
    stream: str = ""  # one sender session (a connection, an app run): a new one restarts seq and device clock

    def __post_init__(self):
        if not isinstance(self.operator_id, str) or not ID_RE.match(self.operator_id):
            raise DecodeError("operator_id", "must match [A-Za-z0-9_.-]{1,64}", self.operator_id)
        for name, lo in (("seq", 0), ("device_ns", 0), ("arrival_ns", -MAX_STAMP)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v < MAX_STAMP:
                raise DecodeError(name, f"expected an integer in [{lo}, 2^63)", v)
            object.__setattr__(self, name, int(v))
        for side in SIDES:
            if not isinstance(getattr(self, side), SidePacket):
                raise DecodeError(side, "expected a SidePacket", type(getattr(self, side)).__name__)
        if not isinstance(self.stream, str) or len(self.stream) > MAX_STREAM:
            raise DecodeError("stream", f"expected a string of at most {MAX_STREAM} characters", self.stream)
        object.__setattr__(self, "buttons", MappingProxyType(check_buttons(self.buttons)))

    def side(self, name: str) -> SidePacket:
        return self.left if name == "left" else self.right

    def side_inputs(self) -> dict[str, SideInput]:
        return {s: self.side(s).side_input() for s in SIDES}

    def to_message(self) -> OperatorInput:
        """The ``OperatorInput`` to publish on ``teleop_input(operator_id)`` (seq, device stamp in the header)."""
        hands = {s: HandInput(pos=p.position, quat_wxyz=p.quat_wxyz, tracked=p.tracked,
                              fingers=p.fingers.astype(np.float32)) for s in SIDES for p in (self.side(s),)}
        return OperatorInput.create(seq=self.seq, stamp_ns=self.device_ns, source=self.stream,
                                    operator_id=self.operator_id, buttons=dict(self.buttons), **hands)


def check_buttons(buttons) -> dict[str, float]:
    if not isinstance(buttons, Mapping):
        raise DecodeError("buttons", "expected a map of name -> number", type(buttons).__name__)
    if len(buttons) > MAX_BUTTONS:
        raise DecodeError("buttons", f"at most {MAX_BUTTONS} buttons, got {len(buttons)}")
    out = {}
    for k, v in buttons.items():
        if not isinstance(k, str) or not 1 <= len(k) <= MAX_BUTTON_NAME:
            raise DecodeError("buttons", f"names must be 1..{MAX_BUTTON_NAME} characters", k)
        try:
            x = float(v) if isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating)) else None
        except OverflowError:
            x = None
        if x is None or not np.isfinite(x):
            raise DecodeError(f"buttons.{k}", "expected a finite number or a boolean", v)
        out[k] = x
    return out


def packet_from_message(msg: OperatorInput, arrival_ns: int, transport: str = "zenoh") -> OperatorPacket:
    """An ``OperatorInput`` as a packet: seq, device time and stream from ``header.seq`` / ``header.stamp_ns`` /
    ``header.source``."""
    sides = {s: SidePacket(h.pos, h.quat_wxyz, h.tracked, h.fingers, side=s)
             for s in SIDES for h in (getattr(msg, s),)}
    return OperatorPacket(msg.operator_id, msg.header.seq, msg.header.stamp_ns, arrival_ns, sides["left"],
                          sides["right"], msg.buttons, transport, msg.header.source)
