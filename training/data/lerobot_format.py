"""The LeRobot dataset v3.0 layout, in one place for the exporter and the reader (learnt from LeRobot's
``datasets/utils.py`` / ``dataset_metadata.py``; written here from the format, not copied)::

    meta/info.json                                   codebase_version "v3.0", fps, features, totals, path templates
    meta/stats.json                                  per feature: min, max, mean, std, count, q01 q10 q50 q90 q99
    meta/tasks.parquet                               task (the pandas index) -> task_index
    meta/episodes/chunk-000/file-000.parquet         one row per episode: length, tasks, where its rows / video are
    data/chunk-000/file-000.parquet                  one row per frame, many episodes per file
    videos/<video_key>/chunk-000/file-000.mp4        many episodes per file, located by from/to timestamps

Files roll over when they pass a size limit (an episode never spans two files); a chunk folder holds at most
``chunks_size`` files.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
INFO_PATH, STATS_PATH, TASKS_PATH = "meta/info.json", "meta/stats.json", "meta/tasks.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
IMAGE_KEY = "observation.images.{camera}"
STATE_KEY, ACTION_KEY = "observation.state", "action"
INDEX_FEATURES = {  # present in every LeRobot dataset, filled by the recorder
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def next_file(chunk_index: int, file_index: int, chunks_size: int = CHUNKS_SIZE) -> tuple[int, int]:
    """The (chunk, file) after this one: a chunk folder holds ``chunks_size`` files."""
    return (chunk_index + 1, 0) if file_index == chunks_size - 1 else (chunk_index, file_index + 1)


def array_stats(x: np.ndarray, axis=0, keepdims: bool = False) -> dict[str, np.ndarray]:
    """min, max, mean, std, count and the quantiles of ``x`` over ``axis`` (float64 in, plain arrays out)."""
    x = np.asarray(x, np.float64)
    out = {"min": x.min(axis, keepdims=keepdims), "max": x.max(axis, keepdims=keepdims),
           "mean": x.mean(axis, keepdims=keepdims), "std": x.std(axis, keepdims=keepdims),
           "count": np.array([x.shape[0] if axis == 0 else x.size // x.shape[-1]])}
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(x, q, axis=axis, keepdims=keepdims)
    return out


def pixel_histogram(frames: np.ndarray) -> np.ndarray:
    """RGB uint8 frames (N, H, W, 3) -> per-channel value counts (3, 256); histograms of episodes add up."""
    x = np.asarray(frames)
    if x.dtype != np.uint8 or x.ndim != 4 or x.shape[-1] != 3:
        raise ValueError(f"frames: expected uint8 (N, H, W, 3), got {x.dtype} {x.shape}")
    return np.stack([np.bincount(x[..., c].ravel(), minlength=256) for c in range(3)]).astype(np.int64)


def image_stats(hist: np.ndarray, num_frames: int) -> dict[str, np.ndarray]:
    """Per-channel stats of pixels scaled to [0, 1] from their histogram (3, 256), exactly what ``array_stats``
    gives on the pixels (quantiles with linear interpolation, as numpy's default), shaped (3, 1, 1) as LeRobot
    keeps image stats; ``count`` is the number of frames."""
    v = np.arange(256) / 255.0
    n = hist.sum(1)
    mean = hist @ v / n
    std = np.sqrt(np.maximum(hist @ v ** 2 / n - mean ** 2, 0.0))
    nz = [np.flatnonzero(h) for h in hist]
    out = {"min": np.array([v[z[0]] for z in nz]), "max": np.array([v[z[-1]] for z in nz]), "mean": mean,
           "std": std}
    cum = np.cumsum(hist, 1)

    def kth(k: np.ndarray) -> np.ndarray:  # the k-th smallest pixel value per channel (0-based)
        return v[[np.searchsorted(cum[c], k[c], side="right") for c in range(3)]]

    for q in QUANTILES:
        pos = q * (n - 1)
        lo, hi = np.floor(pos).astype(np.int64), np.ceil(pos).astype(np.int64)
        out[f"q{round(q * 100):02d}"] = kth(lo) + (pos - lo) * (kth(hi) - kth(lo))
    return {k: val.reshape(3, 1, 1) for k, val in out.items()} | {"count": np.array([int(num_frames)])}


def jsonable(stats: dict) -> dict:
    return {k: jsonable(v) if isinstance(v, dict) else np.asarray(v).tolist() for k, v in stats.items()}


def tasks_table(tasks: list[str]) -> pa.Table:
    """``meta/tasks.parquet`` as pandas writes a DataFrame indexed by ``task``: column task_index, index column
    task, and the pandas metadata that makes ``pandas.read_parquet`` restore the index."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    pandas_meta = {
        "index_columns": ["task"], "column_indexes": [], "creator": {"library": "ew2d"}, "pandas_version": "2.2.3",
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                     "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def vector_feature(names: list[str], dtype: str = "float32") -> dict:
    return {"dtype": dtype, "shape": [len(names)], "names": list(names)}


def video_feature(h: int, w: int, fps: int, codec: str, pix_fmt: str) -> dict:
    return {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": h, "video.width": w, "video.codec": codec, "video.pix_fmt": pix_fmt,
                     "video.is_depth_map": False, "video.fps": fps, "video.channels": 3, "has_audio": False}}
