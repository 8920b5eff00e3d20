"""The codec's wire level, below the schema: size limits, msgpack framing, and the ndarray / image / numpy-scalar maps.

An ndarray travels as ``{b"__ndarray__": True, b"data": <bytes>, b"dtype": "<f4", b"shape": [..]}`` (openpi-client's
convention; marker keys are msgpack bin, so no str key of a user's map can be mistaken for one), an image as
``{b"__image__": "jpeg", b"data": <bytes>, b"shape": [h, w, 3]}``, an openpi numpy scalar as ``__npgeneric__``.
``unpack_plain`` checks size and framing; ``revive`` turns the marker maps into arrays / ``EncodedImage``s, each
failure a ``DecodeError`` naming the map's path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from shared.errors import DecodeError
from shared.images import EncodedImage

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


def pack_ndarray(a: np.ndarray) -> dict:
    wire_dtype = WIRE_DTYPES.get(a.dtype)
    if wire_dtype is None:
        if a.dtype.kind not in "biuf":
            raise TypeError(f"unsupported dtype {a.dtype} (only bool/int/uint/float arrays travel)")
        a = a.astype(a.dtype.newbyteorder("<"))  # big-endian
        wire_dtype = a.dtype.str
    # tobytes() is C order whatever the layout
    return {b"__ndarray__": True, b"data": a.tobytes(), b"dtype": wire_dtype, b"shape": list(a.shape)}


WIRE_DTYPES = {np.dtype(s): s for s in ALLOWED_DTYPES if s[0] in "<|"}  # dtype -> its name on the wire


def _key(m: dict, name: str, bname: bytes):
    v = m.get(bname)
    return m.get(name) if v is None else v


def path_of(parts: tuple) -> str:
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
    return np.frombuffer(data, dtype=dtype).reshape(shape)  # read-only: a view of the bytes, which nobody else holds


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


def revive_marker(m: dict, field: str, limits: Limits) -> Any:
    """A marker map -> its value; a map without a marker is returned as it is."""
    if b"__ndarray__" in m:
        return unpack_ndarray(m, field, limits)
    if b"__image__" in m:
        return decode_image(m, field)
    if b"__npgeneric__" in m:
        return unpack_npgeneric(m, field)
    return m


def revive(obj: Any, parts: tuple, limits: Limits) -> Any:
    """Turn the wire's marker maps back into values, in place (only containers are visited)."""
    if type(obj) is dict:
        out = revive_marker(obj, path_of(parts), limits)
        if out is not obj:
            return out
        for k, v in obj.items():
            if type(v) is dict or type(v) is list:
                obj[k] = revive(v, (*parts, k), limits)
        return obj
    if type(obj) is list:
        for i, v in enumerate(obj):
            if type(v) is dict or type(v) is list:
                obj[i] = revive(v, (*parts, i), limits)
    return obj


_KW: dict[Limits, dict] = {}
_SMALL_KW = dict(raw=False, strict_map_key=False, max_ext_len=0)


def unpack_plain(data: bytes, limits: Limits = DEFAULT_LIMITS) -> Any:
    """msgpack bytes -> python objects, marker maps left as they are (size and framing checked)."""
    if type(data) is not bytes:
        if not isinstance(data, (bytearray, memoryview)):
            raise DecodeError("payload", "must be bytes", type(data).__name__)
        data = bytes(data)
    n = len(data)
    if n > limits.max_payload_bytes:
        raise DecodeError("payload", f"larger than the limit of {limits.max_payload_bytes} bytes", n)
    if n == 0:
        raise DecodeError("payload", "is empty")
    if n <= 65536 and (limits is DEFAULT_LIMITS or n <= limits.max_str_len and n <= limits.max_container_len):
        kw = _SMALL_KW  # no string or container can outgrow a payload this small: msgpack's own limit suffices
    else:
        kw = _KW.get(limits)  # (hashing Limits, as rarely as a payload this large arrives)
        if kw is None:
            kw = _KW[limits] = dict(_SMALL_KW, max_str_len=limits.max_str_len, max_bin_len=limits.max_payload_bytes,
                                    max_array_len=limits.max_container_len, max_map_len=limits.max_container_len)
    try:
        return _unpackb(data, **kw)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError) as e:
        raise DecodeError("payload", f"not valid msgpack ({type(e).__name__}: {e})") from None


_unpackb = msgpack.unpackb


def unpack(data: bytes, limits: Limits = DEFAULT_LIMITS) -> Any:
    """msgpack bytes -> python objects with arrays and images revived (no schema check)."""
    return revive(unpack_plain(data, limits), (), limits)
