"""A small reader of LeRobot dataset v3.0 folders (``training.data.lerobot_format``), written against the
published layout so an export can be checked without the ``lerobot`` package (whose import needs torchvision).

    ds = LeRobotV3("exports/r_v3")
    ep = ds.episode(0)   # {"observation.state": (T, 24), "action": (T, 24), "tasks": [...], "frames": {key: (T,H,W,3)}}

Every inconsistency is a ``LeRobotFormatError`` naming the file and the field.
"""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from training.data import lerobot_format as F


class LeRobotFormatError(ValueError):
    pass


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise LeRobotFormatError(f"{path}: unreadable ({e})") from None


def _matrix(table: pa.Table, name: str, where: str) -> np.ndarray:
    if name not in table.column_names:
        raise LeRobotFormatError(f"{where}: column {name!r} missing")
    col = table.column(name).combine_chunks()
    flat = col.flatten() if pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type) else col
    return np.asarray(flat.to_numpy(zero_copy_only=False)).reshape(len(col), -1)


class LeRobotV3:
    """Meta loaded at once; data files and decoded videos on demand (cached per file)."""

    REQUIRED_INFO = ("codebase_version", "fps", "features", "total_episodes", "total_frames", "total_tasks",
                     "chunks_size", "data_path")

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.info = _read_json(self.root / F.INFO_PATH)
        missing = [k for k in self.REQUIRED_INFO if k not in self.info]
        if missing:
            raise LeRobotFormatError(f"{F.INFO_PATH}: missing {missing}")
        if self.info["codebase_version"] != F.CODEBASE_VERSION:
            raise LeRobotFormatError(f"{F.INFO_PATH}: codebase_version: expected {F.CODEBASE_VERSION!r}, "
                                     f"got {self.info['codebase_version']!r}")
        self.fps = self.info["fps"]
        self.features: dict = self.info["features"]
        absent = [k for k in F.INDEX_FEATURES if k not in self.features]
        if absent:
            raise LeRobotFormatError(f"{F.INFO_PATH}: features: missing index features {absent}")
        self.video_keys = [k for k, v in self.features.items() if v.get("dtype") == "video"]
        self.stats = _read_json(self.root / F.STATS_PATH)
        tasks = pq.read_table(self.root / F.TASKS_PATH)
        index_cols = json.loads((tasks.schema.metadata or {}).get(b"pandas", b"{}")).get("index_columns", [])
        if index_cols != ["task"] or "task_index" not in tasks.column_names:
            raise LeRobotFormatError(f"{F.TASKS_PATH}: expected task_index indexed by 'task', got {tasks.schema}")
        self.tasks = dict(zip(tasks.column("task_index").to_pylist(), tasks.column("task").to_pylist()))
        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise LeRobotFormatError("meta/episodes: no episode files")
        self.episodes = [row for f in files for row in pq.read_table(f).to_pylist()]
        self._check_totals()
        self._data: dict[tuple[int, int], pa.Table] = {}
        self._video: dict[tuple[str, int, int], dict[int, np.ndarray]] = {}

    def _check_totals(self) -> None:
        eps, info = self.episodes, self.info
        if [e["episode_index"] for e in eps] != list(range(len(eps))) or len(eps) != info["total_episodes"]:
            raise LeRobotFormatError(f"meta/episodes: episode_index must run 0..{info['total_episodes'] - 1}")
        if sum(e["length"] for e in eps) != info["total_frames"] or len(self.tasks) != info["total_tasks"]:
            raise LeRobotFormatError(f"{F.INFO_PATH}: total_frames / total_tasks disagree with the meta files")
        at = 0
        for e in eps:
            if e["dataset_from_index"] != at or e["dataset_to_index"] != at + e["length"]:
                raise LeRobotFormatError(f"meta/episodes: episode {e['episode_index']}: dataset_from/to_index "
                                         f"not contiguous")
            at = e["dataset_to_index"]

    def __len__(self) -> int:
        return len(self.episodes)

    def _data_file(self, chunk: int, file: int) -> pa.Table:
        if (chunk, file) not in self._data:
            path = self.root / self.info["data_path"].format(chunk_index=chunk, file_index=file)
            self._data[(chunk, file)] = pq.read_table(path)
        return self._data[(chunk, file)]

    def _frames(self, key: str, chunk: int, file: int) -> dict[int, np.ndarray]:
        """Decoded frames of one mp4, by frame number round(time * fps)."""
        if (key, chunk, file) not in self._video:
            path = self.root / self.info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)
            with av.open(str(path)) as c:
                self._video[(key, chunk, file)] = {round(f.time * self.fps): f.to_ndarray(format="rgb24")
                                                   for f in c.decode(video=0)}
        return self._video[(key, chunk, file)]

    def episode(self, i: int, video: bool = True) -> dict:
        """Episode ``i``: its feature columns (T, d), ``tasks`` (per frame), ``frames`` {video key: (T, H, W, 3)}."""
        if not 0 <= i < len(self):
            raise IndexError(f"episode {i} out of range [0, {len(self)})")
        e = self.episodes[i]
        where = f"data file of episode {i}"
        table = self._data_file(e["data/chunk_index"], e["data/file_index"])
        ep_col = table.column("episode_index").to_numpy()
        rows = table.filter(pa.array(ep_col == i))
        if len(rows) != e["length"]:
            raise LeRobotFormatError(f"{where}: {len(rows)} rows, meta/episodes says length {e['length']}")
        out = {"episode_index": i, "length": e["length"], "source": e.get("source"), "meta": e}
        for k, ft in self.features.items():
            if ft["dtype"] == "video" or k not in rows.column_names:
                continue
            m = _matrix(rows, k, where)
            out[k] = m if ft["shape"] != [1] else m[:, 0]
        if not np.array_equal(out["frame_index"], np.arange(e["length"])):
            raise LeRobotFormatError(f"{where}: frame_index must run 0..{e['length'] - 1}")
        out["tasks"] = [self.tasks[int(t)] for t in out["task_index"]]
        out["frames"] = {}
        for key in self.video_keys if video else ():
            pre = f"videos/{key}/"
            frames = self._frames(key, e[pre + "chunk_index"], e[pre + "file_index"])
            first = round(e[pre + "from_timestamp"] * self.fps)
            n = round(e[pre + "to_timestamp"] * self.fps) - first
            if n != e["length"] or any(first + t not in frames for t in range(n)):
                raise LeRobotFormatError(f"{key}: episode {i} spans {n} decodable frames, length is {e['length']}")
            out["frames"][key] = np.stack([frames[first + t] for t in range(n)])
        return out
