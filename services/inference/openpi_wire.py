"""The openpi-client websocket protocol and the plain ``/v1/act`` body, as data: observation dicts in, response
dicts out, and ``OpenpiSession``, the protocol of one connection (frame bytes in, reply out). Transport-free:
``ws_server`` (the dedicated port) and ``app`` (the uvicorn routes) only move the bytes.

Protocol (openpi ``WebsocketPolicyServer`` / ``openpi_client.WebsocketClientPolicy``): on connect the server sends
the policy metadata (a msgpack map); then each binary frame from the client is one msgpack observation dict
(numpy arrays in openpi's ``__ndarray__`` convention) and the server answers one binary frame,
``{"actions": float32 (H, 24), "server_timing": {"infer_ms": ..}, ...}``. An error is answered as a *text* frame
(the client raises ``RuntimeError`` with it); the connection stays open for the next observation.

Observation keys (anything else is rejected, so typos surface):

    state         float[24]   required  measured joint state q, layout of paper eq. (6)
                                        [left_arm 6 rad, left_hand 6 in [0,1], right_arm 6, right_hand 6]
    images        {camera: image}   required: top, wrist_left, wrist_right (240x320 by default); an image is
                              a uint8 (H, W, 3) RGB array (an ndarray, or nested lists in JSON), the JPEG/PNG file's
                              bytes (msgpack bin), its base64 text (JSON; a ``data:image/...;base64,`` prefix is
                              allowed), or ``shared.codec``'s image map. Compressed images are decoded only when the
                              policy reads them.
    prompt        str         optional  the language instruction (default "")
    robot_id      str         optional  default "openpi"
    step          int         optional  the robot's control step (default 0)
    dq            float[24]   optional  default zeros
    last_command  float[24]   optional  default = state
    seq, stamp_ns int         optional  echoed back as obs_seq / obs_stamp_ns (default 0 / now)

``POST /v1/act`` takes the same dict as JSON or msgpack, or a full ``Observation`` (recognised by its "header").
"""

from __future__ import annotations

import base64
import binascii
import json
import logging
import time
from typing import Any

import numpy as np
from pydantic import ValidationError

from shared import codec
from shared.codec_fast import Bail
from shared.errors import DecodeError
from shared.images import EncodedImage, image_header_shape
from shared.messages import ActionChunk, Observation
from services.inference.host import INLINE_MAX_BYTES, PolicyHost
from services.inference.policy import ObservationError

KEYS = ("state", "images", "prompt", "robot_id", "step", "dq", "last_command", "seq", "stamp_ns")
_KEYSET = frozenset(KEYS)
_FIELD_TO_KEY = {"q": "state", "instruction": "prompt"}
_MAGIC = ((b"\xff\xd8", "jpeg"), (b"\x89PNG\r\n\x1a\n", "png"))
_SCHEMA = {"name": Observation.SCHEMA, "version": Observation.VERSION}
_ZEROS = np.zeros(24, np.float32)  # the default dq
_ZEROS.setflags(write=False)
_ZEROS_WIRE = codec.pack_ndarray(_ZEROS)  # ... as a wire map, for the compiled check (its quickest form)
_FAST = codec.fast_path(Observation)  # the compiled check of the schema (None if the codec has none for it)
NOT_BINARY = "bad observation: frames must be binary msgpack maps"
log = logging.getLogger("ew2d.inference.openpi")


def observation_from_dict(d: Any, source: str = "openpi") -> Observation:
    """An openpi observation dict (arrays revived) -> a validated Observation; ObservationError names the bad key."""
    check_keys(d)
    try:  # one validation pass, header included
        return Observation.model_validate(_as_observation(d, source, plain_images(d["images"])))
    except ValidationError as e:
        err = e.errors()[0]
        loc = [str(p) for p in err["loc"]]
        if loc and loc[0] == "header":
            loc = ["seq" if "seq" in loc else "stamp_ns"]
        if loc:
            loc[0] = _FIELD_TO_KEY.get(loc[0], loc[0])
        raise ObservationError(".".join(loc) or "observation", err["msg"], _shown(err.get("input"))) from None


def decode_msgpack(data: bytes, source: str = "openpi") -> Observation:
    """msgpack bytes -- the openpi keys, or a full Observation (it has a "header") -> Observation.

    The codec's compiled check (``codec.fast_path``) runs on the raw map first; anything it does not vouch for
    (an error, a float64 state, an image as file bytes, ...) is parsed again and takes the pydantic path, whose
    error names the field. Both accept and reject the same payloads."""
    return decode_held(data, source)[0]


def decode_held(data: bytes, source: str = "openpi") -> tuple[Observation, Any]:
    """``decode_msgpack``, and the unpacked map: a server holds it until its reply is sent, so that freeing the
    frame's buffers (the raw images' bytes, ~0.7 MB) is not on the client's wait."""
    raw = codec.unpack_plain(data)
    full = type(raw) is dict and "header" in raw
    if _FAST is not None and type(raw) is dict:
        try:
            if full:
                return _FAST(raw), raw
            check_keys(raw)
            return _FAST(_as_observation(raw, source, raw["images"], _ZEROS_WIRE)), raw
        except Bail:
            pass
    d = codec.unpack(data)
    return (codec.validate(d, Observation) if full else observation_from_dict(d, source)), raw


def check_keys(d: Any) -> None:
    """ObservationError unless ``d`` is a map of known openpi keys with the required ones."""
    if type(d) is not dict:
        raise ObservationError("observation", "must be a map", type(d).__name__)
    if not _KEYSET.issuperset(d) or "state" not in d or "images" not in d:
        unknown = [k for k in d if k not in _KEYSET]
        if unknown:
            raise ObservationError(sorted(map(str, unknown))[0], f"unknown observation key; valid: {', '.join(KEYS)}")
        raise ObservationError("state" if "state" not in d else "images", "Field required")


def _as_observation(d: dict, source: str, images: Any, zeros: Any = _ZEROS) -> dict:
    """The Observation wire map of an openpi dict (header built here; defaults filled in)."""
    state = d["state"]
    header = {"schema": _SCHEMA, "seq": d.get("seq", 0), "stamp_ns": d.get("stamp_ns") or time.time_ns(),
              "source": source}
    return {"header": header, "robot_id": d.get("robot_id", "openpi"), "step": d.get("step", 0), "q": state,
            "dq": d.get("dq", zeros), "last_command": d.get("last_command", state), "images": images,
            "instruction": d.get("prompt", ""), "mode": "policy"}


def plain_images(images: Any) -> Any:
    """Compressed images given as file bytes or base64 text -> ``EncodedImage`` (header checked, pixels lazy);
    arrays, nested lists and codec image maps pass through to the schema's own validation."""
    if type(images) is not dict:
        return images  # the schema names it: "images: Input should be a valid dictionary"
    out = dict(images)
    for name, v in images.items():
        if isinstance(v, str):
            out[name] = _compressed(_unbase64(v, f"images.{name}"), f"images.{name}")
        elif isinstance(v, (bytes, bytearray)):
            out[name] = _compressed(bytes(v), f"images.{name}")
    return out


def _unbase64(text: str, field: str) -> bytes:
    if text.startswith("data:"):
        text = text.partition(",")[2]
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise ObservationError(field, "not a JPEG/PNG image: a string must be the base64 of the file's bytes",
                               f"{len(text)} characters") from None


def _compressed(data: bytes, field: str) -> EncodedImage:
    fmt = next((f for magic, f in _MAGIC if data.startswith(magic)), None)
    head = image_header_shape(data, fmt) if fmt else None
    if head is None:
        raise ObservationError(field, "not a JPEG/PNG image (no JPEG or PNG header)", f"{len(data)} bytes")
    return EncodedImage(data, fmt, (head[0], head[1], 3), field)


def decode_body(body: bytes, fmt: str, source: str = "http") -> Observation:
    """A ``/v1/act`` body (``fmt`` "msgpack" or "json") -> Observation: a full Observation when it carries a
    "header", else the plain openpi keys. DecodeError names the field."""
    if fmt == "msgpack":
        return decode_msgpack(body, source)
    try:
        d = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DecodeError("payload", f"not valid JSON ({e})") from None
    if type(d) is dict and "header" in d:
        if "images" in d:
            d["images"] = plain_images(d["images"])
        return codec.validate(d, Observation)
    return observation_from_dict(d, source)


def _shown(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return f"array shape={list(v.shape)} dtype={v.dtype}"
    if isinstance(v, (list, dict)) and len(v) > 8:
        return f"{type(v).__name__} of length {len(v)}"
    return v


def response_dict(chunk: ActionChunk, infer_s: float, prev_total_s: float | None) -> dict[str, Any]:
    timing = {"infer_ms": infer_s * 1e3}
    if prev_total_s is not None:
        timing["prev_total_ms"] = prev_total_s * 1e3
    return {"actions": codec.pack_ndarray(np.asarray(chunk.actions, np.float32)), "obs_seq": chunk.obs_seq,
            "obs_stamp_ns": chunk.obs_stamp_ns, "dt": chunk.dt, "policy_id": chunk.policy_id,
            "server_timing": timing}


class OpenpiSession:
    """The openpi protocol of one connection over ``host``, whatever moves the bytes: send ``hello()`` first; per
    frame (bytes, or str for a text frame) call ``answer`` -- where ``inline(len(frame))`` says so, on the event
    loop, else on a worker thread -- send what it returns (bytes as a binary frame, str as a text frame: the error
    the client raises), then call ``sent`` with the time the frame arrived. One frame at a time. Only decoding,
    the policy and packing the reply come before the send; the metrics are recorded by ``sent``."""

    __slots__ = ("host", "transport", "prev_total_s", "_infer_s")

    def __init__(self, host: PolicyHost, transport: str = "websocket"):
        self.host, self.transport = host, transport
        self.prev_total_s: float | None = None  # reported to the client as server_timing.prev_total_ms
        self._infer_s = 0.0

    def hello(self) -> bytes:
        return codec.packb(self.host.metadata)

    def inline(self, nbytes: int) -> bool:
        """Whether a frame of ``nbytes`` is answered on the caller's event loop (a quick policy, a small frame)."""
        return nbytes <= INLINE_MAX_BYTES and self.host.quick

    def answer(self, frame: bytes | str) -> tuple[bytes | str, ActionChunk | None, Any]:
        """(reply, chunk, held): the msgpack reply, or the error text (chunk None); ``held`` (the observation and
        its unpacked map) comes back so the caller frees the frame's buffers after sending, off the client's wait."""
        host = self.host
        if type(frame) is not bytes:
            if type(frame) is str:
                host.bad_input(self.transport)
                return NOT_BINARY, None, None
            frame = bytes(frame)
        try:
            held = obs, _ = decode_held(frame)
        except DecodeError as e:
            host.bad_input(self.transport)
            return f"bad observation: {e}", None, None
        try:
            chunk, self._infer_s = host.act(obs, self.transport, record=False)
        except DecodeError as e:  # the policy's own check (missing camera, wrong size): counted by host.act
            return f"bad observation: {e}", None, held
        except Exception as e:
            log.exception("openpi inference failed")
            return f"inference failed: {type(e).__name__}: {e}", None, held
        return codec.packb(response_dict(chunk, self._infer_s, self.prev_total_s)), chunk, held

    def sent(self, chunk: ActionChunk | None, t0: float) -> None:
        """The reply to the frame that arrived at ``t0`` (perf_counter) is sent: record the outcome and times."""
        if chunk is not None:
            self.prev_total_s = total = time.perf_counter() - t0
            self.host.finished(self.transport, total, chunk.obs_stamp_ns, self._infer_s)
