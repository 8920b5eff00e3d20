"""The headset bridge protocol, as data (no web framework): frames in, packets and replies out.

One websocket connection per operator (``README.md``, "Websocket bridge", documents it with examples). A client
frame is a JSON text frame or a msgpack binary frame holding one map:

    {"type": "input", "seq": 17, "stamp_ns": 1718000000123456789,          # or "stamp_s": 12.345678 (float)
     "left":  {"pos": [x, y, z], "quat_wxyz": [w, x, y, z], "tracked": true, "fingers": [6 numbers]},
     "right": {...}, "buttons": {"engage": 1.0}}
    {"type": "ping", "stamp_ns": ...}                                        # -> pong with the counters

"type" defaults to "input". The server answers a binary frame in msgpack and a text frame in JSON: nothing for a
good input frame; ``{"type": "error", "field": ..., "error": ...}`` for a bad one (the connection stays open);
``{"type": "pong", ...}`` for a ping. It greets each connection with ``hello`` (JSON text).

``BridgeSession`` is one connection: ``handle(frame) -> reply | None``; valid packets go to the sink (a
``sources.PacketSink``, usually a ``QueuedSource``), bad frames are counted there as ``invalid``.
"""

from __future__ import annotations

import itertools
import json
import time

import msgpack
import numpy as np

from services.teleop.packet import MAX_STAMP, OperatorPacket, SidePacket
from services.teleop.sources import PacketSink
from shared.action_layout import SIDES
from shared.errors import DecodeError

PROTOCOL, VERSION = "ew2d.teleop.bridge", 1
RATE_HZ = 90.0  # what the teleop loop expects; faster input is accepted, the hygiene keeps the newest
MAX_FRAME_BYTES = 64 << 10
TOP_KEYS = {"type", "seq", "stamp_ns", "stamp_s", "left", "right", "buttons"}
SIDE_KEYS = {"pos", "quat_wxyz", "tracked", "fingers"}
_IDENTITY = [1.0, 0.0, 0.0, 0.0]
_connections = itertools.count(1)


def decode_frame(frame: str | bytes) -> dict:
    """The map in a text (JSON) or binary (msgpack) frame, or a DecodeError naming ``frame``."""
    if len(frame) > MAX_FRAME_BYTES:
        raise DecodeError("frame", f"{len(frame)} bytes, above the limit of {MAX_FRAME_BYTES}")
    try:
        obj = json.loads(frame) if isinstance(frame, str) else msgpack.unpackb(frame, raw=False)
    except (ValueError, msgpack.UnpackException) as e:
        kind = "JSON" if isinstance(frame, str) else "msgpack"
        raise DecodeError("frame", f"not valid {kind} ({e})") from None
    if not isinstance(obj, dict):
        raise DecodeError("frame", "the top level must be a map", type(obj).__name__)
    return obj


def _int(obj: dict, key: str) -> int:
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < MAX_STAMP:
        raise DecodeError(key, "expected an integer in [0, 2^63)", v)
    return v


def device_stamp_ns(obj: dict) -> int:
    """``stamp_ns`` (integer ns) or ``stamp_s`` (seconds, for clients without 64-bit integers), exactly one."""
    has_ns, has_s = "stamp_ns" in obj, "stamp_s" in obj
    if has_ns == has_s:
        raise DecodeError("stamp_ns", "give exactly one of stamp_ns (integer ns) or stamp_s (seconds)")
    if has_ns:
        return _int(obj, "stamp_ns")
    v = obj["stamp_s"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v < MAX_STAMP * 1e-9:
        raise DecodeError("stamp_s", "expected a non-negative number of seconds", v)
    return int(round(v * 1e9))


def parse_side(obj, side: str) -> SidePacket:
    if not isinstance(obj, dict):
        raise DecodeError(side, "expected a map with pos, quat_wxyz, tracked, fingers", type(obj).__name__)
    extra = sorted(set(obj) - SIDE_KEYS, key=str)
    if extra:
        raise DecodeError(f"{side}.{extra[0]}", f"unknown field (expected {', '.join(sorted(SIDE_KEYS))})")
    tracked = obj.get("tracked", True)
    if not isinstance(tracked, bool):
        raise DecodeError(f"{side}.tracked", "expected true or false", tracked)
    for key in ("pos", "quat_wxyz"):
        if key not in obj and tracked:
            raise DecodeError(f"{side}.{key}", "missing (may be left out only while tracked is false)")
    return SidePacket(obj.get("pos", [0.0, 0.0, 0.0]), obj.get("quat_wxyz", _IDENTITY), tracked,
                      obj.get("fingers", np.zeros(6)), side=side)


def parse_input(obj: dict, operator_id: str, arrival_ns: int, stream: str = "") -> OperatorPacket:
    """An input frame's map as a packet, or a DecodeError naming the first bad field."""
    extra = sorted(set(obj) - TOP_KEYS, key=str)
    if extra:
        raise DecodeError(str(extra[0]), f"unknown field (expected {', '.join(sorted(TOP_KEYS))})")
    for key in ("seq", *SIDES):
        if key not in obj:
            raise DecodeError(key, "missing")
    left, right = (parse_side(obj[s], s) for s in SIDES)
    return OperatorPacket(operator_id, _int(obj, "seq"), device_stamp_ns(obj), arrival_ns, left, right,
                          obj.get("buttons", {}), "bridge", stream)


class BridgeSession:
    """One connection of one operator: frames in, replies out, packets into ``sink``."""

    def __init__(self, sink: PacketSink, operator_id: str):
        self.sink, self.operator_id = sink, operator_id
        self.stream = f"bridge-{next(_connections)}-{time.time_ns()}"
        self.received = self.errors = 0
        self.last_error = ""

    def hello(self) -> str:
        return json.dumps({"type": "hello", "protocol": PROTOCOL, "version": VERSION, "operator_id": self.operator_id,
                           "rate_hz": RATE_HZ, "encodings": ["json", "msgpack"], "max_frame_bytes": MAX_FRAME_BYTES})

    def handle(self, frame: str | bytes) -> str | bytes | None:
        arrival = self.sink.now_ns()
        seq = None
        try:
            obj = decode_frame(frame)
            seq = obj.get("seq")
            kind = obj.get("type", "input")
            if kind == "ping":
                echo = obj.get("stamp_ns")
                return self._reply(frame, {"type": "pong", "stamp_ns": echo if type(echo) is int else None,
                                           "server_ns": time.time_ns(), "received": self.received,
                                           "errors": self.errors})
            if kind != "input":
                raise DecodeError("type", "expected 'input' or 'ping'", kind)
            packet = parse_input(obj, self.operator_id, arrival, self.stream)
        except Exception as e:  # noqa: BLE001 -- a frame never ends the connection; a decoder bug is named too
            if not isinstance(e, DecodeError):
                e = DecodeError("frame", f"could not be read ({type(e).__name__}: {e})")
            self.errors += 1
            self.last_error = str(e)
            self.sink.reject("invalid", f"bridge {self.operator_id}: {e}")
            seq = seq if type(seq) is int and 0 <= seq < MAX_STAMP else None
            return self._reply(frame, {"type": "error", "field": e.field, "error": str(e), "seq": seq})
        self.received += 1
        self.sink.put(packet)
        return None

    @staticmethod
    def _reply(frame: str | bytes, obj: dict) -> str | bytes:
        return json.dumps(obj) if isinstance(frame, str) else msgpack.packb(obj, use_bin_type=True)
