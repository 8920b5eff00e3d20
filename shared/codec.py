"""msgpack codec for the messages. Never pickle.

Wire format: a msgpack map of the message's fields (``header.schema`` = {name, version}). numpy arrays travel as
``{"__ndarray__": true, "data": <bytes>, "dtype": "<f4", "shape": [..]}`` -- openpi-client's convention (marker keys
as msgpack bin, as openpi packs them, so no str key of a user's dict can be mistaken for one), so openpi peers
interoperate (its ``__npgeneric__`` scalars are read too). Images (the fields in
``Message.IMAGE_FIELDS``) are JPEG-encoded by default as ``{b"__image__": "jpeg", b"data": <bytes>, b"shape": [h, w, 3]}``;
``image_format="raw"`` sends them as plain ndarrays.

``decode`` validates, in order: size, msgpack framing, structure, schema name and version, ndarray dtype / shape /
byte length, image headers, then the pydantic schema (shapes, finiteness, ranges). Every failure raises
``DecodeError`` whose message names the field and the bad value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel, ValidationError

from shared.errors import DecodeError
from shared.images import EncodedImage, ImageSet, encode_pixels
from shared.messages import MESSAGE_TYPES, Message

M = TypeVar("M", bound=Message)

ALLOWED_DTYPES = frozenset(
    np.dtype(t).str for t in ("?", "u1", "i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "<f2", "<f4", "<f8")
) | {"|b1", "|u1", "|i1"}
MAX_NDIM = 8


@dataclass(frozen=True)
class Limits:
    """Size limits enforced by the decoder."""

    max_payload_bytes: int = 64 << 20
    max_array_bytes: int = 48 << 20
    max_str_len: int = 1 << 20
    max_container_len: int = 1 << 16


DEFAULT_LIMITS = Limits()


# ----------------------------------------------------------------------------------------------- encoding
def pack_ndarray(a: np.ndarray) -> dict:
    if a.dtype.kind not in "biuf":
        raise TypeError(f"unsupported dtype {a.dtype} (only bool/int/uint/float arrays travel)")
    a = np.ascontiguousarray(a)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    return {b"__ndarray__": True, b"data": a.tobytes(), b"dtype": a.dtype.str, b"shape": list(a.shape)}


def _default(obj: Any):
    if isinstance(obj, np.ndarray):
        return pack_ndarray(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def encode_image(img: np.ndarray | EncodedImage, image_format: str = "jpeg", jpeg_quality: int = 90) -> dict:
    """One image as the wire's image map (or a raw ndarray map). Compressed bytes pass through unchanged."""
    if isinstance(img, EncodedImage):
        if img.format == image_format:
            return {b"__image__": img.format, b"data": img.data, b"shape": list(img.shape)}
        img = img.pixels()
    if image_format == "raw":
        return pack_ndarray(img)
    return {b"__image__": image_format, b"data": encode_pixels(img, image_format, jpeg_quality),
            b"shape": list(img.shape)}


def _dump(model: BaseModel) -> dict:
    """A model's fields as a dict under their wire names (what model_dump(by_alias=True) gives, without its cost)."""
    cls = type(model)
    aliases = _ALIASES.get(cls)
    if aliases is None:
        aliases = _ALIASES[cls] = {n: f.serialization_alias or f.alias or n for n, f in cls.model_fields.items()}
    out = {}
    for name, value in model.__dict__.items():
        if isinstance(value, BaseModel):
            value = _dump(value)
        elif type(value) is list:
            value = [_dump(v) if isinstance(v, BaseModel) else v for v in value]
        out[aliases[name]] = value
    return out


_ALIASES: dict[type, dict[str, str]] = {}


def to_wire(msg: Message, image_format: str = "jpeg", jpeg_quality: int = 90) -> dict:
    """The msgpack-ready dict of a message (images encoded)."""
    d = _dump(msg)
    for name in msg.IMAGE_FIELDS:
        images = d[name]
        raw = images._items if isinstance(images, ImageSet) else images
        d[name] = {k: encode_image(v, image_format, jpeg_quality) for k, v in raw.items()}
    return d


def packb(obj: Any) -> bytes:
    """msgpack bytes of plain data (dicts, lists, scalars, numpy arrays in the openpi convention). No schema."""
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def encode(msg: Message, image_format: str = "jpeg", jpeg_quality: int = 90) -> bytes:
    """Serialise a message to msgpack bytes."""
    return packb(to_wire(msg, image_format, jpeg_quality))


# ----------------------------------------------------------------------------------------------- decoding
_CONTAINERS = (dict, list)


def _key(m: dict, name: str, bname: bytes):
    v = m.get(bname)
    return m.get(name) if v is None else v


def _path(parts: tuple) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def unpack_ndarray(m: dict, field: str, limits: Limits = DEFAULT_LIMITS) -> np.ndarray:
    dtype_s, shape, data = _key(m, "dtype", b"dtype"), _key(m, "shape", b"shape"), _key(m, "data", b"data")
    if type(dtype_s) is bytes:
        dtype_s = dtype_s.decode("ascii", "replace")
    if type(dtype_s) is not str or dtype_s not in ALLOWED_DTYPES:
        raise DecodeError(field, "unsupported ndarray dtype", dtype_s)
    if type(shape) not in (list, tuple) or len(shape) > MAX_NDIM:
        raise DecodeError(field, f"ndarray shape must be a list of at most {MAX_NDIM} ints", shape)
    if not all(type(n) is int and n >= 0 for n in shape):
        raise DecodeError(field, "ndarray shape must hold non-negative ints", shape)
    if type(data) is not bytes:
        raise DecodeError(field, "ndarray data must be bytes", type(data).__name__)
    dtype = np.dtype(dtype_s)
    nbytes = math.prod(shape) * dtype.itemsize
    if nbytes > limits.max_array_bytes:
        raise DecodeError(field, f"ndarray larger than {limits.max_array_bytes} bytes", list(shape))
    if len(data) != nbytes:
        raise DecodeError(field, f"ndarray data is {len(data)} bytes, shape {list(shape)} of {dtype_s} needs {nbytes}")
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()


def unpack_npgeneric(m: dict, field: str):
    """openpi-client's numpy-scalar map -> a python scalar."""
    dtype_s, data = _key(m, "dtype", b"dtype"), _key(m, "data", b"data")
    if type(dtype_s) is bytes:
        dtype_s = dtype_s.decode("ascii", "replace")
    if type(dtype_s) is not str or dtype_s not in ALLOWED_DTYPES or type(data) not in (int, float, bool):
        raise DecodeError(field, "bad numpy scalar", dtype_s)
    return np.dtype(dtype_s).type(data).item()


def decode_image(m: dict, field: str) -> EncodedImage:
    """The wire's image map -> EncodedImage (header checked against the declared shape; pixels decoded lazily)."""
    fmt, data, shape = _key(m, "__image__", b"__image__"), _key(m, "data", b"data"), _key(m, "shape", b"shape")
    if type(fmt) is bytes:
        fmt = fmt.decode("ascii", "replace")
    return EncodedImage(data, fmt, shape, field)


def _revive(obj: Any, parts: tuple, limits: Limits) -> Any:
    """Turn the wire's ndarray/image maps back into arrays, in place (only containers are visited)."""
    if type(obj) is dict:
        # markers are msgpack *bin* keys (openpi's convention), so no str key of a user's dict can collide
        if b"__ndarray__" in obj:
            return unpack_ndarray(obj, _path(parts), limits)
        if b"__image__" in obj:
            return decode_image(obj, _path(parts))
        if b"__npgeneric__" in obj:
            return unpack_npgeneric(obj, _path(parts))
        for k, v in obj.items():
            if type(v) in _CONTAINERS:
                obj[k] = _revive(v, (*parts, k), limits)
        return obj
    for i, v in enumerate(obj):
        if type(v) in _CONTAINERS:
            obj[i] = _revive(v, (*parts, i), limits)
    return obj


def unpack(data: bytes, limits: Limits = DEFAULT_LIMITS) -> Any:
    """msgpack bytes -> python objects with arrays revived (no schema check)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError("payload", "must be bytes", type(data).__name__)
    if len(data) > limits.max_payload_bytes:
        raise DecodeError("payload", f"larger than the limit of {limits.max_payload_bytes} bytes", len(data))
    if len(data) == 0:
        raise DecodeError("payload", "is empty")
    kw = dict(raw=False, strict_map_key=False, max_str_len=limits.max_str_len, max_bin_len=limits.max_payload_bytes,
              max_array_len=limits.max_container_len, max_map_len=limits.max_container_len, max_ext_len=0)
    data = bytes(data)
    try:  # fast path: arrays revived by msgpack's object_hook as maps are built
        return msgpack.unpackb(data, object_hook=_hook_for(limits), **kw)
    except DecodeError:
        pass  # a bad array or image: redo it the slow way, which knows the field's path
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError) as e:
        raise DecodeError("payload", f"not valid msgpack ({type(e).__name__}: {e})") from None
    raw = msgpack.unpackb(data, **kw)
    return _revive(raw, (), limits) if type(raw) in _CONTAINERS else raw


_HOOKS: dict[Limits, Any] = {}


def _hook_for(limits: Limits):
    hook = _HOOKS.get(limits)
    if hook is None:
        def hook(m: dict):
            if b"__ndarray__" in m:
                return unpack_ndarray(m, "?", limits)
            if b"__image__" in m:
                return decode_image(m, "image")  # Observation names it images.<camera> when validated
            if b"__npgeneric__" in m:
                return unpack_npgeneric(m, "?")
            return m
        _HOOKS[limits] = hook
    return hook


def _schema_of(obj: Any) -> tuple[str, int]:
    if not isinstance(obj, dict):
        raise DecodeError("payload", "top level must be a map", type(obj).__name__)
    header = obj.get("header")
    if not isinstance(header, dict):
        raise DecodeError("header", "missing or not a map", header)
    schema = header.get("schema")
    if not isinstance(schema, dict):
        raise DecodeError("header.schema", "missing or not a map", schema)
    name, version = schema.get("name"), schema.get("version")
    if not isinstance(name, str):
        raise DecodeError("header.schema.name", "missing or not a string", name)
    if not isinstance(version, int) or isinstance(version, bool):
        raise DecodeError("header.schema.version", "missing or not an int", version)
    return name, version


def validate(obj: Any, expected: type[M] | None = None) -> M:
    """Validate a revived dict against its schema (checked against ``expected`` when given)."""
    name, version = _schema_of(obj)
    cls = MESSAGE_TYPES.get(name)
    if cls is None:
        raise DecodeError("header.schema.name", f"unknown schema; known: {', '.join(MESSAGE_TYPES)}", name)
    if expected is not None and cls is not expected:
        raise DecodeError("header.schema.name", f"expected {expected.SCHEMA}", name)
    if version != cls.VERSION:
        raise DecodeError("header.schema.version", f"unsupported version of {name}; supported: {cls.VERSION}", version)
    try:
        return cls.model_validate(obj)
    except ValidationError as e:
        err = e.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "payload"
        raise DecodeError(field, err["msg"], _shown(err.get("input"))) from None


def _shown(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return f"array shape={list(v.shape)} dtype={v.dtype}"
    if isinstance(v, (bytes, dict, list)) and len(v) > 16:
        return f"{type(v).__name__} of length {len(v)}"
    return v


def decode(data: bytes, expected: type[M] | None = None, limits: Limits = DEFAULT_LIMITS) -> M:
    """msgpack bytes -> validated message. Raises ``DecodeError`` naming the bad field."""
    return validate(unpack(data, limits), expected)
