"""Validated numpy-array field types for the pydantic messages.

Each factory returns an ``Annotated[np.ndarray, ...]`` that accepts an ndarray or a (nested) list, checks the
shape (``None`` = any length), casts to the declared dtype and, for float arrays, rejects NaN/Inf. Errors raised
here become ``DecodeError``s naming the field in the codec.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import BeforeValidator, PlainSerializer, WithJsonSchema

from shared.images import MAX_IMAGE_SIDE, EncodedImage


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


def _validator(shape, dtype, finite: bool, bounds):
    dtype = np.dtype(dtype)

    fixed = None not in shape

    def validate(v: Any) -> np.ndarray:
        if fixed and type(v) is np.ndarray and v.dtype == dtype and v.shape == shape:  # fast path (decoded wire)
            if finite and dtype.kind == "f" and not np.isfinite(v).all():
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
        _check_shape(a, shape, bounds)
        a = a.astype(dtype, copy=False)
        if finite and dtype.kind == "f" and not np.isfinite(a).all():
            raise ValueError("contains NaN or Inf")
        return a

    return validate


def array_field(shape: tuple[int | None, ...], dtype=np.float32, *, finite: bool = True, bounds=(1, 1 << 20)):
    """A pydantic field type for an ndarray of the given shape and dtype."""
    return Annotated[
        np.ndarray,
        BeforeValidator(_validator(tuple(shape), dtype, finite, bounds)),
        PlainSerializer(lambda a: np.asarray(a).tolist(), when_used="json"),
        WithJsonSchema({"type": "array", "description": f"{np.dtype(dtype).name} array of shape {_fmt(shape)}"}),
    ]


_pixels = _validator((None, None, 3), np.uint8, False, (1, MAX_IMAGE_SIDE))


def _image_validator(v: Any) -> np.ndarray | EncodedImage:
    return v if isinstance(v, EncodedImage) else _pixels(v)


# One image: an RGB uint8 (H, W, 3) array, or an EncodedImage still in its wire form (decoded lazily).
Image = Annotated[
    Any,
    BeforeValidator(_image_validator),
    WithJsonSchema({"type": "array", "description": f"uint8 RGB image (H, W, 3), sides 1..{MAX_IMAGE_SIDE}"}),
]
