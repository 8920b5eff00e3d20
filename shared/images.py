"""Camera images in messages: RGB uint8 (H, W, 3), JPEG on the wire by default, decoded lazily.

``ImageSet`` is the read-only mapping behind ``Observation.images``. A message decoded from the wire keeps each
image's compressed bytes and decodes the pixels on first access (then caches them), so a service that only
forwards or records observations never pays for a decode -- and re-publishing or recording passes the original
JPEG bytes through, with no second lossy encode. At decode time the image header is parsed and checked against
the declared shape; a body that fails to decode raises ``DecodeError`` naming the image on first access.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from typing import Any

import cv2
import numpy as np

from shared.errors import DecodeError

MAX_IMAGE_SIDE = 4096
_JPEG_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_JPEG_BARE = frozenset({0xD8, 0x01, *range(0xD0, 0xD8)})  # markers without a length field


def image_header_shape(data: bytes, fmt: str) -> tuple[int, int, int] | None:
    """(h, w, channels) read from a JPEG SOF or PNG IHDR header, without decoding; None if not found."""
    if fmt == "png":
        if len(data) >= 26 and data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR":
            w, h = struct.unpack(">II", data[16:24])
            channels = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(data[25], 0)
            return h, w, channels
        return None
    if type(data) is not bytes:
        data = bytes(data)
    for head, shape, _, _ in _JPEG_HEADS:  # a camera's frames share their header: seen before, it needs no walk
        if data.startswith(head):
            return shape
    shape, end = _walk_jpeg(data)
    if shape is not None and end <= 4096:
        h, w, c = shape
        valid = 0 < h <= MAX_IMAGE_SIDE and 0 < w <= MAX_IMAGE_SIDE and c in (1, 3)
        if len(_JPEG_HEADS) >= 16:
            del _JPEG_HEADS[-1]
        _JPEG_HEADS.insert(0, (data[:end], shape, [h, w, 3] if valid else None, (h, w, 3)))
    return shape


# Recent JPEG headers, newest first, searched by prefix (no slice or hash of the data): the bytes up to the end of
# the frame header (which alone decide the walk), the (h, w, channels) it gives, the [h, w, 3] a declared shape
# must be for EncodedImage to accept the image (None: none is) and the shape it then has
_JPEG_HEADS: list[tuple[bytes, tuple[int, int, int], list[int] | None, tuple[int, int, int]]] = []


def _walk_jpeg(data: bytes) -> tuple[tuple[int, int, int] | None, int]:
    """The frame header's (h, w, channels) and the number of bytes read to find it (which alone decide it)."""
    if data[:2] != b"\xff\xd8":
        return None, 0
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None, 0
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
        elif marker in _JPEG_SOF:
            if i + 10 > n:
                return None, 0
            return ((data[i + 5] << 8) | data[i + 6], (data[i + 7] << 8) | data[i + 8], data[i + 9]), i + 10
        elif marker in _JPEG_BARE:
            i += 2
        else:
            length = (data[i + 2] << 8) | data[i + 3]
            if marker == 0xDA or length < 2:  # start of scan before any frame header
                return None, 0
            i += 2 + length
    return None, 0


def decode_pixels(data: bytes, field: str, shape: tuple[int, int, int]) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DecodeError(field, "not a decodable image", f"{len(data)} bytes")
    if bgr.shape != tuple(shape):
        raise DecodeError(field, f"decoded image shape {list(bgr.shape)} differs from declared", list(shape))
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def encode_pixels(img: np.ndarray, fmt: str, jpeg_quality: int = 90) -> bytes:
    if fmt not in ("jpeg", "png"):
        raise ValueError(f"image format must be 'jpeg' or 'png', got {fmt!r}")
    bgr = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", bgr, params)
    if not ok:
        raise ValueError("image encoding failed")
    return buf.tobytes()


class EncodedImage:
    """Compressed bytes + declared shape; ``pixels()`` decodes once and caches."""

    __slots__ = ("data", "format", "shape", "_pixels")

    def __init__(self, data: bytes, fmt: str, shape: tuple[int, int, int], field: str = "image"):
        """``field`` names the image in the errors of these checks."""
        if fmt != "jpeg" and fmt != "png":
            raise DecodeError(field, "unknown image format", fmt)
        if type(data) is not bytes:
            if not isinstance(data, (bytes, bytearray)):
                raise DecodeError(field, "image data must be non-empty bytes")
            data = bytes(data)
        if not data:
            raise DecodeError(field, "image data must be non-empty bytes")
        if (type(shape) is not tuple and type(shape) is not list) or len(shape) != 3:
            raise DecodeError(field, f"image shape must be [h, w, 3] with sides 1..{MAX_IMAGE_SIDE}", shape)
        h, w, c = shape
        if type(h) is not int or type(w) is not int or type(c) is not int or not (
                1 <= h <= MAX_IMAGE_SIDE and 1 <= w <= MAX_IMAGE_SIDE and c == 3):
            raise DecodeError(field, f"image shape must be [h, w, 3] with sides 1..{MAX_IMAGE_SIDE}", shape)
        shape = (h, w, c)
        head = image_header_shape(data, fmt)
        if head is None:
            raise DecodeError(field, f"not a {fmt} image (no readable header)", f"{len(data)} bytes")
        if head[0] != h or head[1] != w or (head[2] != 1 and head[2] != 3):
            raise DecodeError(field, f"{fmt} header says {head[0]}x{head[1]}x{head[2]}, declared", list(shape))
        self.data, self.format, self.shape = data, fmt, shape
        self._pixels: np.ndarray | None = None

    def __repr__(self) -> str:
        return f"EncodedImage({self.format}, {self.shape[0]}x{self.shape[1]}x{self.shape[2]}, {len(self.data)} bytes)"

    def pixels(self, field: str = "image") -> np.ndarray:
        """The RGB pixels, decoded on the first call (a failure raises DecodeError naming ``field``)."""
        if self._pixels is None:
            self._pixels = decode_pixels(self.data, field, self.shape)
        return self._pixels


def image_from_wire(m: dict, max_bytes: int = 0) -> EncodedImage | None:
    """The codec's fast path for a wire image map: what ``EncodedImage(data, fmt, shape)`` makes of it, or None
    where that fails or the map is not in its plain form (the slow path decides). A JPEG whose header was seen
    before needs no walk and no second round of checks: the header's bytes already decided its size."""
    data, shape = m.get(b"data"), m.get(b"shape")
    if type(data) is bytes and m.get(b"__image__") == "jpeg" and b"__ndarray__" not in m:
        for head, _, valid, declared in _JPEG_HEADS:
            if data.startswith(head):
                if shape == valid and type(shape[0]) is int and type(shape[1]) is int and type(shape[2]) is int:
                    img = _new(EncodedImage)  # what __init__ makes of it, without checking again
                    img.data, img.format, img.shape, img._pixels = data, "jpeg", declared, None
                    return img
                break
    fmt = m.get(b"__image__")
    if b"__ndarray__" in m or type(fmt) is not str or data is None or shape is None:
        return None  # an ndarray map first, as the slow path revives it; str keys, bytes formats: the slow path
    try:
        return EncodedImage(data, fmt, shape)
    except DecodeError:
        return None


_new = object.__new__


class ImageSet(Mapping):
    """Read-only mapping camera name -> RGB uint8 array (decoded on first access). ``prefix`` + the camera name is
    what a decoding error names (``images.top`` in an Observation)."""

    def __init__(self, items: Mapping[str, np.ndarray | EncodedImage] | None = None, prefix: str = ""):
        self._items: dict[str, np.ndarray | EncodedImage] = dict(items or {})
        self._prefix = prefix

    @classmethod
    def adopt(cls, items: dict[str, np.ndarray | EncodedImage], prefix: str = "") -> ImageSet:
        """An ImageSet over ``items`` itself, not a copy (for a dict nobody else holds)."""
        out = cls.__new__(cls)
        out._items, out._prefix = items, prefix
        return out

    def __getitem__(self, name: str) -> np.ndarray:
        v = self._items[name]
        if type(v) is EncodedImage:
            return v._pixels if v._pixels is not None else v.pixels(self._prefix + name)
        return v

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def encoded(self, name: str) -> EncodedImage | None:
        """The compressed form this image arrived in, if any."""
        v = self._items[name]
        return v if isinstance(v, EncodedImage) else None

    def shape(self, name: str) -> tuple[int, ...]:
        v = self._items[name]
        return v.shape if isinstance(v, EncodedImage) else v.shape

    def __repr__(self) -> str:
        return "ImageSet(" + ", ".join(f"{k}={self.shape(k)}" for k in self._items) + ")"

    def __eq__(self, other: Any) -> bool:
        if not isinstance(other, Mapping) or set(self) != set(other):
            return False
        return all(np.array_equal(self[k], other[k]) for k in self)
