"""EpisodeStore: a dataset folder of committed episodes; opens writers and readers."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from shared import action_layout as al
from shared.episodes.format import (
    EPISODE_DIR, FORMAT_NAME, FORMAT_VERSION, PARTIAL_PREFIX, EpisodeFormatError, write_json_durable,
)
from shared.episodes.reader import Episode
from shared.episodes.writer import EpisodeWriter


class EpisodeStore:
    """``root`` holds ``dataset.json`` and ``episodes/``. Created on first use."""

    def __init__(self, root: str | Path, *, fps: float = al.CONTROL_HZ, create: bool = True):
        self.root = Path(root)
        self.episodes_dir = self.root / "episodes"
        info_file = self.root / "dataset.json"
        if info_file.is_file():
            try:
                self.info = json.loads(info_file.read_text())
            except ValueError as e:
                raise EpisodeFormatError(f"{info_file}: not valid JSON ({e})") from None
            if self.info.get("format") != FORMAT_NAME or self.info.get("version") != FORMAT_VERSION:
                raise EpisodeFormatError(f"{info_file}: format {self.info.get('format')!r} "
                                         f"v{self.info.get('version')}, expected {FORMAT_NAME!r} v{FORMAT_VERSION}")
            if self.info.get("action_names") != list(al.NAMES):
                raise EpisodeFormatError(f"{info_file}: action layout differs from this code's")
        elif create:
            self.episodes_dir.mkdir(parents=True, exist_ok=True)
            self.info = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "fps": fps,
                         "action_names": list(al.NAMES), "action_units": list(al.UNITS)}
            write_json_durable(info_file, self.info)
        else:
            raise FileNotFoundError(f"no episode dataset at {self.root} (dataset.json missing)")
        self.episodes_dir.mkdir(parents=True, exist_ok=True)

    def begin_episode(self, *, source: str, instruction: str = "", task: str = "", image_format: str = "jpeg",
                      jpeg_quality: int = 95, **meta) -> EpisodeWriter:
        """A writer for a new episode; extra keyword arguments go into its metadata (seed=..., robot_id=...)."""
        return EpisodeWriter(self.episodes_dir, source=source, instruction=instruction, task=task,
                             image_format=image_format, jpeg_quality=jpeg_quality, meta=meta)

    def episode_indices(self) -> list[int]:
        return sorted(int(m.group(1)) for p in self.episodes_dir.iterdir() if (m := EPISODE_DIR.match(p.name)))

    def __len__(self) -> int:
        return len(self.episode_indices())

    def load(self, index: int) -> Episode:
        path = self.episodes_dir / f"episode_{index:06d}"
        if not path.is_dir():
            raise KeyError(f"no episode {index} in {self.root}; have {self.episode_indices()}")
        return Episode(path)

    def __iter__(self):
        for i in self.episode_indices():
            yield self.load(i)

    def partial_episodes(self) -> list[Path]:
        """Folders of episodes whose writer never committed (crashed or raised)."""
        return sorted(p for p in self.episodes_dir.iterdir() if p.name.startswith(PARTIAL_PREFIX))

    def discard_partials(self) -> int:
        parts = self.partial_episodes()
        for p in parts:
            shutil.rmtree(p, ignore_errors=True)
        return len(parts)
