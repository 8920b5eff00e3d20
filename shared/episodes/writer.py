"""EpisodeWriter: records one episode into a ``.partial-*`` folder, then commits it with one atomic rename."""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from shared.action_layout import ACTION_DIM
from shared.images import ImageSet, encode_pixels
from shared.episodes.format import (
    CAMERA_NAME, EPISODE_DIR, PARTIAL_PREFIX, SOURCES, EpisodeFormatError, episode_dirname, fsync_path,
    write_json_durable,
)


def _vec(name: str, v: Any) -> np.ndarray:
    a = np.asarray(v, dtype=np.float32)
    if a.shape != (ACTION_DIM,):
        raise EpisodeFormatError(f"{name} must have shape ({ACTION_DIM},), got {a.shape}")
    if not np.isfinite(a).all():
        raise EpisodeFormatError(f"{name} contains NaN or Inf")
    return a


def _fixed_list(rows: list[np.ndarray]) -> pa.FixedSizeListArray:
    flat = np.stack(rows).astype(np.float32).reshape(-1) if rows else np.zeros(0, np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), ACTION_DIM)


class EpisodeWriter:
    """Use via ``EpisodeStore.begin_episode(...)`` as a context manager.

    Leaving the ``with`` block normally commits the episode; an exception leaves it as a partial folder (not
    loaded as an episode, kept for inspection), and re-raises.
    """

    def __init__(self, episodes_dir: Path, *, source: str, instruction: str = "", task: str = "",
                 image_format: str = "jpeg", jpeg_quality: int = 95, meta: dict | None = None):
        if source not in SOURCES:
            raise EpisodeFormatError(f"source must be one of {SOURCES}, got {source!r}")
        if image_format not in ("jpeg", "png"):
            raise EpisodeFormatError(f"image_format must be 'jpeg' or 'png', got {image_format!r}")
        self._episodes_dir = episodes_dir
        self.path = episodes_dir / f"{PARTIAL_PREFIX}{uuid.uuid4().hex}"
        self.path.mkdir(parents=True)
        self._ext = ".jpg" if image_format == "jpeg" else ".png"
        self._quality = int(jpeg_quality)
        self.meta: dict[str, Any] = {
            "source": source, "instruction": instruction, "task": task, "image_format": image_format,
            "started_ns": time.time_ns(), **(meta or {}),
        }
        self._cols: dict[str, list] = {k: [] for k in ("step", "stamp_ns", "q", "dq", "action", "intervention",
                                                       "instruction")}
        self._cameras: tuple[str, ...] | None = None
        self._has_dq: bool | None = None
        self.committed_path: Path | None = None

    def __len__(self) -> int:
        return len(self._cols["step"])

    def add_step(self, *, q, action, images: Mapping[str, np.ndarray] | None = None, dq=None,
                 intervention: bool = False, instruction: str | None = None, stamp_ns: int | None = None) -> int:
        """Append one step (o_t, l, q_t, A_t). Frames are written to disk at once. Returns the step index."""
        if self.committed_path is not None:
            raise EpisodeFormatError("episode already committed")
        images = images or {}
        q, action = _vec("q", q), _vec("action", action)
        dqv = None if dq is None else _vec("dq", dq)
        cams = tuple(sorted(images))
        if self._cameras is None:
            bad = [c for c in cams if not CAMERA_NAME.match(c)]
            if bad:
                raise EpisodeFormatError(f"bad camera names {bad}")
        elif cams != self._cameras:
            raise EpisodeFormatError(f"step cameras {cams} differ from the episode's {self._cameras}")
        elif (dqv is not None) != self._has_dq:
            raise EpisodeFormatError("dq must be given at every step or at none")
        encoded = {c: self._encode(c, images) for c in cams}  # all validated before anything is written
        if self._cameras is None:
            self._cameras, self._has_dq = cams, dqv is not None
        step = len(self)
        for c, data in encoded.items():
            d = self.path / "frames" / c
            d.mkdir(parents=True, exist_ok=True)
            (d / f"{step:06d}{self._ext}").write_bytes(data)
        cols = self._cols
        cols["step"].append(step)
        cols["stamp_ns"].append(time.time_ns() if stamp_ns is None else int(stamp_ns))
        cols["q"].append(q)
        cols["dq"].append(dqv)
        cols["action"].append(action)
        cols["intervention"].append(bool(intervention))
        cols["instruction"].append(self.meta["instruction"] if instruction is None else str(instruction))
        return step

    def _encode(self, camera: str, images) -> bytes:
        enc = images.encoded(camera) if isinstance(images, ImageSet) else None
        if enc is not None and enc.format == self.meta["image_format"]:
            return enc.data  # the frame as it arrived on the wire: no second lossy encode
        img = np.asarray(images[camera])
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise EpisodeFormatError(f"image {camera!r} must be uint8 (H, W, 3) RGB, got {img.dtype} {img.shape}")
        return encode_pixels(img, self.meta["image_format"], self._quality)

    def set_meta(self, **fields) -> None:
        """Add episode-level metadata (e.g. success, score); JSON-serialisable values."""
        self.meta.update(fields)

    def commit(self) -> Path:
        """Write steps and metadata, fsync, and make the episode visible under the next free index."""
        if self.committed_path is not None:
            return self.committed_path
        c = self._cols
        arrays = {
            "step": pa.array(c["step"], pa.int32()),
            "stamp_ns": pa.array(c["stamp_ns"], pa.int64()),
            "q": _fixed_list(c["q"]),
            "action": _fixed_list(c["action"]),
            "intervention": pa.array(c["intervention"], pa.bool_()),
            "instruction": pa.array(c["instruction"], pa.string()),
        }
        if self._has_dq:
            arrays["dq"] = _fixed_list(c["dq"])
        steps_file = self.path / "steps.parquet"
        pq.write_table(pa.table(arrays), steps_file)
        fsync_path(steps_file)
        frames = self.path / "frames"
        if frames.exists():
            for cam_dir in frames.iterdir():
                for f in cam_dir.iterdir():
                    fsync_path(f)
                fsync_path(cam_dir)
            fsync_path(frames)
        self.meta.update(num_steps=len(self), cameras=list(self._cameras or ()), has_dq=bool(self._has_dq),
                         finished_ns=time.time_ns())
        write_json_durable(self.path / "meta.json", self.meta)
        fsync_path(self.path)
        self.committed_path = self._publish()
        return self.committed_path

    def _publish(self) -> Path:
        taken = [int(m.group(1)) for p in self._episodes_dir.iterdir() if (m := EPISODE_DIR.match(p.name))]
        index = max(taken, default=-1) + 1
        while True:
            target = self._episodes_dir / episode_dirname(index)
            if not target.exists():
                try:
                    os.rename(self.path, target)  # atomic; fails if another writer took the name first
                    fsync_path(self._episodes_dir)
                    return target
                except OSError:
                    pass
            index += 1

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
        return False
