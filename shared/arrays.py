"""Validated numpy-array field types for the pydantic messages.

Each factory returns an ``Annotated[np.ndarray, ...]`` that accepts an ndarray or a (nested) list, checks the
shape (``None`` = any length), casts to the declared dtype and, for float arrays, rejects NaN/Inf. Errors raised
here become ``DecodeError``s naming the field in the codec.
"""

from __future__ import annotations

import math
import warnings
from typing import Annotated, Any, Callable

import numpy as np
from pydantic import BeforeValidator, PlainSerializer, WithJsonSchema

from shared.images import MAX_IMAGE_SIDE, EncodedImage, image_from_wire


def _check_shape(a: np.ndarray, shape: tuple[int | None, ...], bounds: tuple[int, int] | None) -> None:
    if a.ndim != len(shape):
        raise ValueError(f"expected {len(shape)} dims {_fmt(shape)}, got shape {a.shape}")
    for got, want in zip(a.shape, shape):
        if want is not None and got != want:
            raise ValueError(f"expected shape {_fmt(shape)}, got {a.shape}")
    if bounds is not None:
        lo, hi = bounds
        free = [got for got, want in zip(a.shape, shape) if want is None]
        if any(n < lo or n > hi for n in free):
            raise ValueError(f"free dimensions must be in [{lo}, {hi}], got shape {a.shape}")


def _fmt(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"


class ArraySpec:
    """One array field's contract: shape (``None`` = free, within ``bounds``), dtype, finiteness.

    Called, it is the field's pydantic validator. ``from_wire`` is the codec's fast path: the array of a wire
    ndarray map that already has this dtype and shape (and is finite where required), exactly what reviving the map
    and calling the validator returns -- or None for anything else, which the slow path then rejects or converts.
    """

    wire_marker = b"__ndarray__"

    def __init__(self, shape: tuple[int | None, ...], dtype, finite: bool, bounds: tuple[int, int] | None):
        self.shape, self.dtype, self.bounds = shape, np.dtype(dtype), bounds
        self.finite = finite and self.dtype.kind == "f"
        self.fixed = None not in shape
        self.from_wire = _wire_reader(self)

    def __call__(self, v: Any) -> np.ndarray:
        dtype = self.dtype
        if self.fixed and type(v) is np.ndarray and v.dtype == dtype and v.shape == self.shape:  # decoded wire
            if self.finite and not _all_finite(v):
                raise ValueError("contains NaN or Inf")
            return v
        if isinstance(v, np.ndarray):
            a = v
        elif isinstance(v, (list, tuple)):
            try:
                a = np.asarray(v)
            except ValueError as e:  # ragged lists
                raise ValueError(f"not a regular array: {e}") from None
        else:
            raise ValueError(f"expected an array, got {type(v).__name__}")
        if a.dtype.kind not in "biuf":
            raise ValueError(f"expected a numeric array, got dtype {a.dtype}")
        if dtype.kind == "u" and a.dtype.kind == "f":
            raise ValueError(f"expected dtype {dtype}, got {a.dtype}")
        if dtype.kind == "u" and a.dtype != dtype:
            if a.size and (a.min() < 0 or a.max() > np.iinfo(dtype).max):
                raise ValueError(f"values out of range for {dtype}")
        _check_shape(a, self.shape, self.bounds)
        a = a.astype(dtype, copy=False)
        if self.finite and not _all_finite(a):
            raise ValueError("contains NaN or Inf")
        return a



def _wire_reader(spec: ArraySpec) -> Callable[[dict, int], np.ndarray | None]:
    """``from_wire`` of a spec, specialised to its shape: a vector of fixed length, a shape whose first dimension
    alone is free (an (N, 24) chunk), or any. Each checks the map, tests finiteness on the bytes (``_finite``) and
    returns a read-only view of them -- the bytes object the unpacker made is the array's, nobody else holds it, and
    it cannot change. The tail is written out in each, as it is the hot path."""
    dtype, finite, shape = spec.dtype, spec.finite, spec.shape
    wire_dtype, itemsize, frombuffer = dtype.str, dtype.itemsize, np.frombuffer
    lo, hi = spec.bounds or (0, 1 << 62)
    suspect = SUSPECT.get(itemsize)

    if spec.fixed and len(shape) == 1 and shape[0] <= SCAN_MAX:
        want, nbytes, top = list(shape), shape[0] * itemsize, itemsize - 1

        def vector(m: dict, max_bytes: int) -> np.ndarray | None:
            data, dims = m.get(b"data"), m.get(b"shape")
            if (type(data) is not bytes or len(data) != nbytes or m.get(b"dtype") != wire_dtype or dims != want
                    or type(dims[0]) is not int or nbytes > max_bytes):
                return None
            if finite and 1 in data[top::itemsize].translate(suspect):  # a huge or non-finite value: exactly
                flat = frombuffer(data, dtype)
                return flat if _all_finite(flat) else None
            return frombuffer(data, dtype)

        return vector
    if shape and shape[0] is None and None not in shape[1:]:
        rest, row_bytes, ndim = list(shape[1:]), math.prod(shape[1:]) * itemsize, len(shape)
        zeros: dict[int, np.ndarray] = {}  # by length, for the dot product: a chunk's length seldom changes

        def first_free(m: dict, max_bytes: int) -> np.ndarray | None:
            data, dims = m.get(b"data"), m.get(b"shape")
            if (type(data) is not bytes or m.get(b"dtype") != wire_dtype or type(dims) is not list
                    or len(dims) != ndim or type(h := dims[0]) is not int or not lo <= h <= hi
                    or len(data) != h * row_bytes or len(data) > max_bytes or dims[1:] != rest or not _ints(dims)):
                return None
            flat = frombuffer(data, dtype)
            if finite:
                if flat.size <= SCAN_MAX or flat.size > 1 << 16:
                    if not _finite(data, flat):
                        return None
                else:
                    z = zeros.get(h)
                    if z is None:
                        if len(zeros) >= 16:
                            zeros.clear()
                        z = zeros[h] = np.zeros(flat.size, dtype)
                    if flat.dot(z) != 0:
                        return None
            return flat.reshape(dims)

        return first_free

    def any_shape(m: dict, max_bytes: int) -> np.ndarray | None:
        data, dims = m.get(b"data"), m.get(b"shape")
        if (m.get(b"dtype") != wire_dtype or type(data) is not bytes or type(dims) is not list
                or len(dims) != len(shape)):
            return None
        for got, want in zip(dims, shape):
            if type(got) is not int or (got != want if want is not None else not lo <= got <= hi):
                return None
        if len(data) != math.prod(dims) * itemsize or len(data) > max_bytes:
            return None
        flat = frombuffer(data, dtype)
        if finite and not _finite(data, flat):
            return None
        return flat.reshape(dims)

    return any_shape


# A little-endian float's last byte holds its sign and the top of its exponent: a non-finite value (exponent all
# ones) has all of these bits set. ``bytes.translate`` maps each such byte to 1 and every other byte to 0, so a 1
# in the last bytes of the elements marks a value to test exactly (NaN, Inf, or a few huge finite ones); the common
# array needs one pass over its bytes, and no numpy call.
SUSPECT = {n: bytes(int(b & mask == mask) for b in range(256)) for n, mask in ((2, 0x7C), (4, 0x7F), (8, 0x7F))}
SCAN_MAX = 128  # elements; beyond, the dot product of ``_all_finite`` is faster than the strided slice


def _finite(data: bytes, flat: np.ndarray) -> bool:
    """Whether the float array ``flat`` viewing the little-endian ``data`` holds no NaN/Inf."""
    n = flat.itemsize
    if flat.size <= SCAN_MAX and 1 not in data[n - 1::n].translate(SUSPECT[n]):
        return True
    return _all_finite(flat)


def _ints(dims: list) -> bool:
    """Whether the dimensions after the first (checked already) are ints (equal to ints, they may be floats)."""
    if len(dims) == 2:
        return type(dims[1]) is int
    return all(type(n) is int for n in dims)


def _all_finite(a: np.ndarray) -> bool:
    """Whether a float array holds no NaN/Inf, in one dot product with zeros: x * 0 is 0 for every finite x and NaN
    for NaN and +-Inf (no overflow is possible, unlike a sum or a sum of squares)."""
    if a.size > 1 << 16:  # not worth a cached zero vector that large
        return bool(np.isfinite(a).all())
    flat = a if a.ndim == 1 else a.reshape(-1)
    return bool(flat.dot(_zeros(flat.dtype, flat.size)) == 0)


_ZEROS: dict[np.dtype, np.ndarray] = {}
# that dot product flags Inf * 0 as an invalid operation: it is how an Inf is found here, not a fault
warnings.filterwarnings("ignore", "invalid value encountered in dot", RuntimeWarning, r"shared\.arrays")


def _zeros(dtype: np.dtype, n: int) -> np.ndarray:
    z = _ZEROS.get(dtype)
    if z is None or z.size < n:
        z = _ZEROS[dtype] = np.zeros(max(n, 4096), dtype)
    return z[:n]


def array_field(shape: tuple[int | None, ...], dtype=np.float32, *, finite: bool = True, bounds=(1, 1 << 20)):
    """A pydantic field type for an ndarray of the given shape and dtype."""
    return Annotated[
        np.ndarray,
        BeforeValidator(ArraySpec(tuple(shape), dtype, finite, bounds)),
        PlainSerializer(lambda a: np.asarray(a).tolist(), when_used="json"),
        WithJsonSchema({"type": "array", "description": f"{np.dtype(dtype).name} array of shape {_fmt(shape)}"}),
    ]


class _ImageValidator:
    """An image field's validator: an EncodedImage passes (its header was checked against its shape when it was
    made), anything else must be RGB uint8 pixels. ``from_wire`` is the codec's fast path for a wire image map."""

    wire_marker = b"__image__"
    pixels = ArraySpec((None, None, 3), np.uint8, False, (1, MAX_IMAGE_SIDE))

    def __call__(self, v: Any) -> np.ndarray | EncodedImage:
        return v if isinstance(v, EncodedImage) else self.pixels(v)

    from_wire = staticmethod(image_from_wire)


# One image: an RGB uint8 (H, W, 3) array, or an EncodedImage still in its wire form (decoded lazily).
Image = Annotated[
    Any,
    BeforeValidator(_ImageValidator()),
    WithJsonSchema({"type": "array", "description": f"uint8 RGB image (H, W, 3), sides 1..{MAX_IMAGE_SIDE}"}),
]
