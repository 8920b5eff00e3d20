"""Shared constants and small file helpers of the episode format."""

from __future__ import annotations

import json
import os
import re
import uuid
from pathlib import Path

from shared.kit.types import ID_RE

FORMAT_NAME = "ew2d-episodes"
FORMAT_VERSION = 1
SOURCES = ("HB", "HT", "G", "R")  # in-the-wild ego, task-specific ego, glove, robot (paper Alg. 1)
EPISODE_DIR = re.compile(r"^episode_(\d{6,})$")
PARTIAL_PREFIX = ".partial-"
CAMERA_NAME = ID_RE  # camera names follow the id alphabet


class EpisodeFormatError(ValueError):
    """An episode on disk (or one being written) does not follow the format."""


def episode_dirname(index: int) -> str:
    return f"episode_{index:06d}"


def fsync_path(path: Path) -> None:
    """fsync a file or a directory (so a rename inside it is durable)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_bytes_durable(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file, fsync, rename: readers see all or nothing."""
    tmp = path.with_name(f"{path.name}.{uuid.uuid4().hex[:12]}.tmp")  # unique: two writers never share one
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json_durable(path: Path, obj: dict) -> None:
    write_bytes_durable(path, json.dumps(obj, indent=2, sort_keys=True).encode())
