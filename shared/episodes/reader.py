"""Episode: read one committed episode (arrays in memory, frames loaded lazily from their files)."""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq

from shared.action_layout import ACTION_DIM
from shared.episodes.format import EpisodeFormatError


def _matrix(table, name: str) -> np.ndarray:
    col = table.column(name).combine_chunks()
    flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float32)
    if flat.size != len(col) * ACTION_DIM:
        raise EpisodeFormatError(f"column {name!r} does not hold {ACTION_DIM} values per step")
    return flat.reshape(len(col), ACTION_DIM)


class Episode:
    """One committed episode: ``meta``, per-step ``q``, ``dq`` (or None), ``action``, ``intervention``,
    ``instruction``, ``stamp_ns``; ``frame(camera, t)`` and ``frames(camera)`` read images (RGB uint8)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        meta_file, steps_file = self.path / "meta.json", self.path / "steps.parquet"
        if not meta_file.is_file() or not steps_file.is_file():
            raise EpisodeFormatError(f"{self.path} is not a complete episode (meta.json/steps.parquet missing)")
        try:
            self.meta: dict = json.loads(meta_file.read_text())
            table = pq.read_table(steps_file)
        except (ValueError, OSError) as e:
            raise EpisodeFormatError(f"{self.path}: unreadable ({e})") from None
        self.step = table.column("step").to_numpy()
        self.stamp_ns = table.column("stamp_ns").to_numpy()
        self.q = _matrix(table, "q")
        self.action = _matrix(table, "action")
        self.dq = _matrix(table, "dq") if "dq" in table.column_names else None
        self.intervention = table.column("intervention").to_numpy(zero_copy_only=False).astype(bool)
        self.instruction = table.column("instruction").to_pylist()
        if self.meta.get("num_steps") != len(self.step):
            raise EpisodeFormatError(f"{self.path}: meta says {self.meta.get('num_steps')} steps, "
                                     f"steps.parquet has {len(self.step)}")
        self.cameras: tuple[str, ...] = tuple(self.meta.get("cameras", ()))
        self._ext = ".jpg" if self.meta.get("image_format", "jpeg") == "jpeg" else ".png"

    def __len__(self) -> int:
        return len(self.step)

    @property
    def source(self) -> str:
        return self.meta["source"]

    @cached_property
    def index(self) -> int:
        return int(self.path.name.split("_")[-1])

    def frame_path(self, camera: str, t: int) -> Path:
        if camera not in self.cameras:
            raise KeyError(f"unknown camera {camera!r}; this episode has {self.cameras}")
        if not 0 <= t < len(self):
            raise IndexError(f"step {t} out of range [0, {len(self)})")
        return self.path / "frames" / camera / f"{t:06d}{self._ext}"

    def frame(self, camera: str, t: int) -> np.ndarray:
        bgr = cv2.imread(str(self.frame_path(camera, t)), cv2.IMREAD_COLOR)
        if bgr is None:
            raise EpisodeFormatError(f"missing or unreadable frame {self.frame_path(camera, t)}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def frames(self, camera: str) -> np.ndarray:
        """All frames of one camera, (T, H, W, 3)."""
        return np.stack([self.frame(camera, t) for t in range(len(self))]) if len(self) else np.zeros((0, 0, 0, 3),
                                                                                                        np.uint8)
