"""msgpack codec for the messages. Never pickle.

Wire format: a msgpack map of the message's fields (``header.schema`` = {name, version}). numpy arrays travel as
``{"__ndarray__": true, "data": <bytes>, "dtype": "<f4", "shape": [..]}`` -- openpi-client's convention (marker keys
as msgpack bin, as openpi packs them, so no str key of a user's dict can be mistaken for one), so openpi peers
interoperate (its ``__npgeneric__`` scalars are read too). Images (the fields in ``Message.IMAGE_FIELDS``) are
JPEG-encoded by default as ``{b"__image__": "jpeg", b"data": <bytes>, b"shape": [h, w, 3]}``; ``image_format="raw"``
sends them as plain ndarrays.

``decode`` validates, in order: size, msgpack framing, structure, schema name and version, ndarray dtype / shape /
byte length, image headers, then the pydantic schema (shapes, finiteness, ranges). Every failure raises
``DecodeError`` whose message names the field and the bad value. Decoded arrays are read-only views of the bytes
they arrived in (no copy; ``np.array(a)`` gives a writable one); images keep their compressed bytes. The wire level
is ``shared.codec_wire``; a message of a known schema first takes the fast path of ``shared.codec_fast`` (the same
checks, compiled from the models, without pydantic's per-field overhead), and anything it does not vouch for takes
the slow one (``validate(unpack(data))``), so both accept and reject exactly the same payloads.
"""

from __future__ import annotations

import threading
import types
import typing
from typing import Annotated, Any, Literal, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel, ValidationError

from shared.codec_fast import Bail, compile_model
from shared.codec_wire import (
    ALLOWED_DTYPES, DEFAULT_LIMITS, MAX_NDIM, WIRE_DTYPES, Limits, decode_image, pack_ndarray, revive, unpack,
    unpack_ndarray, unpack_npgeneric, unpack_plain,
)
from shared.errors import DecodeError
from shared.images import EncodedImage, ImageSet, encode_pixels
from shared.messages import MESSAGE_TYPES, Message

M = TypeVar("M", bound=Message)
__all__ = [  # the wire level's names are the codec's too
    "ALLOWED_DTYPES", "DEFAULT_LIMITS", "MAX_NDIM", "Limits", "decode", "decode_image", "encode", "encode_image",
    "fast_path", "pack_ndarray", "packb", "to_wire", "unpack", "unpack_ndarray", "unpack_npgeneric", "unpack_plain",
    "validate",
]


# ----------------------------------------------------------------------------------------------- encoding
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


def _dump(model: BaseModel, image_format: str = "jpeg", jpeg_quality: int = 90) -> dict:
    """A model's fields as a dict under their wire names, arrays as ndarray maps and image fields encoded (what
    model_dump(by_alias=True) gives, without its cost): by one generated function per model class."""
    return _dumper_of(type(model))(model, image_format, jpeg_quality)


def _dumper_of(cls: type[BaseModel]):
    dump = _DUMPERS.get(cls)
    if dump is None:
        dump = _DUMPERS[cls] = _dumper(cls)
    return dump


_DUMPERS: dict[type, Any] = {}
_SCALARS = (int, float, str, bool, type(None))


def _dumper(cls: type[BaseModel]):
    """``dump(model, image_format, jpeg_quality) -> dict`` for ``cls``: one dict display of its fields (an array of
    a wire dtype as its ndarray map in place, a nested model by its own dumper)."""
    ns: dict[str, Any] = {"ndarray": np.ndarray, "wire_dtype": WIRE_DTYPES.get, "value": _wire_value,
                          "images": _wire_images}
    items = []
    for i, (name, f) in enumerate(cls.model_fields.items()):
        key, ann, x = f.serialization_alias or f.alias or name, f.annotation, f"d[{name!r}]"
        if name in getattr(cls, "IMAGE_FIELDS", ()):
            expr = f"images({x}, fmt, quality)"
        elif ann is np.ndarray:  # tobytes() is C order whatever the layout; any other dtype: pack_ndarray
            expr = (f"{{b'__ndarray__': True, b'data': x.tobytes(), b'dtype': w, b'shape': list(x.shape)}} if "
                    f"type(x := {x}) is ndarray and (w := wire_dtype(x.dtype)) is not None else value(x, fmt, quality)")
        elif isinstance(ann, type) and issubclass(ann, BaseModel) and ann is not cls:
            ns[f"cls_{i}"], ns[f"dump_{i}"] = ann, _dumper_of(ann)
            expr = f"dump_{i}(x, fmt, quality) if type(x := {x}) is cls_{i} else value(x, fmt, quality)"
        elif _plain(ann):
            expr = x  # ints, floats, strs, literals, and dicts of them travel as they are
        else:
            expr = f"value({x}, fmt, quality)"
        items.append(f"        {key!r}: {expr},")
    text = "def dump_model(m, fmt, quality):\n    d = m.__dict__\n    return {\n" + "\n".join(items) + "\n    }\n"
    exec(compile(text, f"<dump of {cls.__name__}>", "exec"), ns)  # noqa: S102 (our own source)
    return ns["dump_model"]


def _plain(ann: Any) -> bool:
    origin = typing.get_origin(ann)
    if origin is Annotated:
        return _plain(typing.get_args(ann)[0])
    if origin is Literal:
        return True
    if origin in (typing.Union, types.UnionType, dict):
        return all(_plain(a) for a in typing.get_args(ann))
    return ann in _SCALARS


def _wire_value(v: Any, image_format: str, jpeg_quality: int) -> Any:
    """A field value of no declared wire form (or not of its declared type): models dumped, arrays packed."""
    if isinstance(v, BaseModel):
        return _dump(v, image_format, jpeg_quality)
    if type(v) is np.ndarray:
        return pack_ndarray(v)
    if type(v) is list:
        return [_wire_value(x, image_format, jpeg_quality) for x in v]
    return v


def _wire_images(images: Any, image_format: str, jpeg_quality: int) -> dict:
    items = images._items if isinstance(images, ImageSet) else images
    return {k: {b"__image__": img.format, b"data": img.data, b"shape": list(img.shape)}  # as received: the same bytes
            if type(img) is EncodedImage and img.format == image_format
            else encode_image(img, image_format, jpeg_quality) for k, img in items.items()}


def to_wire(msg: Message, image_format: str = "jpeg", jpeg_quality: int = 90) -> dict:
    """The msgpack-ready dict of a message (arrays as ndarray maps, images encoded)."""
    return _dump(msg, image_format, jpeg_quality)


_PACKERS = threading.local()


def packb(obj: Any) -> bytes:
    """msgpack bytes of plain data (dicts, lists, scalars, numpy arrays in the openpi convention). No schema."""
    packer = getattr(_PACKERS, "packer", None)
    if packer is None:  # one per thread, its buffer reused (given up after a large message, to free it)
        packer = _PACKERS.packer = msgpack.Packer(default=_default, use_bin_type=True, autoreset=True)
    out = packer.pack(obj)
    if len(out) > 4 << 20:
        _PACKERS.packer = None
    return out


def encode(msg: Message, image_format: str = "jpeg", jpeg_quality: int = 90) -> bytes:
    """Serialise a message to msgpack bytes."""
    return packb(to_wire(msg, image_format, jpeg_quality))


# ----------------------------------------------------------------------------------------------- decoding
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
    """Validate a revived dict against its schema (checked against ``expected`` when given). The slow path."""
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


_FAST: dict[Limits, dict[type, Any]] = {DEFAULT_LIMITS: {cls: compile_model(cls, DEFAULT_LIMITS)
                                                          for cls in MESSAGE_TYPES.values()}}


_DEFAULT_CHECKS = _FAST[DEFAULT_LIMITS]  # looked up without hashing the Limits dataclass on every decode


def fast_path(cls: type[M], limits: Limits = DEFAULT_LIMITS):
    """The compiled fast check of ``cls``: raw (unrevived) map -> message, ``Bail`` when it does not vouch."""
    checks = _FAST.get(limits)
    if checks is None:
        checks = _FAST[limits] = {}
    if cls not in checks:
        checks[cls] = compile_model(cls, limits)
    return checks[cls]


def decode(data: bytes, expected: type[M] | None = None, limits: Limits = DEFAULT_LIMITS) -> M:
    """msgpack bytes -> validated message. Raises ``DecodeError`` naming the bad field."""
    raw = unpack_plain(data, limits)
    if expected is not None:  # its fast path checks header.schema too (the model validator): another one bails
        check = _DEFAULT_CHECKS.get(expected)
    else:  # the class header.schema names, if known; anything odd goes the slow way
        header = raw.get("header") if type(raw) is dict else None
        schema = header.get("schema") if type(header) is dict else None
        name = schema.get("name") if type(schema) is dict else None
        check = _DEFAULT_CHECKS.get(MESSAGE_TYPES.get(name)) if type(name) is str else None
    if check is not None and limits is not DEFAULT_LIMITS:
        check = fast_path(check.model, limits)
    if check is not None:
        try:
            return check(raw)
        except Bail:
            pass
    return validate(revive(raw, (), limits), expected)
