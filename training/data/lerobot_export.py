"""Export episode stores to the LeRobot dataset v3.0 layout (``training.data.lerobot_format``): parquet frames,
one H.264 mp4 stream per camera (PyAV), meta (info.json, stats.json, tasks.parquet, episodes parquet).

    report = export_lerobot(EpisodeCatalog.open(["data/r"]), "exports/r_v3")

Per frame: ``observation.state`` = q_t, ``action`` = A_t (paper eq. (6)), ``intervention``, the index features;
the instruction of each step becomes its task. Episode rows also carry the episode's ``source`` tag (HB/HT/G/R).
All episodes must have the same cameras at the same resolution (LeRobot features are dataset-wide).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from shared.action_layout import NAMES
from shared.episodes import Episode, EpisodeFormatError
from training.data import lerobot_format as F
from training.data.catalog import EpisodeCatalog


@dataclass(frozen=True)
class ExportOptions:
    fps: int = 30
    vcodec: str = "libx264"
    pix_fmt: str = "yuv420p"
    crf: int = 23  # x264 constant rate factor (0 lossless .. 51)
    gop: int = 2  # keyframe interval: short, so random access decodes few frames (LeRobot uses 2 as well)
    chunks_size: int = F.CHUNKS_SIZE
    data_file_mb: float = F.DATA_FILE_MB
    video_file_mb: float = F.VIDEO_FILE_MB
    image_stats_every: int = 5  # image stats from every k-th frame
    robot_type: str = "ew2d_bimanual_piper_revo2"

    def __post_init__(self):
        if self.fps < 1:
            raise ValueError(f"fps: must be >= 1, got {self.fps}")
        if self.vcodec not in av.codecs_available:
            raise ValueError(f"vcodec: {self.vcodec!r} is not available in this PyAV build")
        if not 0 <= self.crf <= 51:
            raise ValueError(f"crf: must be in [0, 51], got {self.crf}")
        for name in ("gop", "chunks_size", "image_stats_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")
        for name in ("data_file_mb", "video_file_mb"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")


class _Rolling:
    """Where the next file of one stream goes: (chunk, file) indices that advance when a file is full."""

    def __init__(self, chunks_size: int):
        self.chunk, self.file, self.chunks_size = 0, 0, chunks_size

    def advance(self) -> None:
        self.chunk, self.file = F.next_file(self.chunk, self.file, self.chunks_size)


class _VideoStream:
    """One camera's mp4 files: frames appended episode after episode, a new file once the limit is passed."""

    def __init__(self, root: Path, key: str, hw: tuple[int, int], opt: ExportOptions):
        self.root, self.key, self.hw, self.opt = root, key, hw, opt
        self.pos, self.container, self.frames = _Rolling(opt.chunks_size), None, 0

    def path(self) -> Path:
        return self.root / F.VIDEO_PATH.format(video_key=self.key, chunk_index=self.pos.chunk,
                                               file_index=self.pos.file)

    def _open(self) -> None:
        p = self.path()
        p.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(p), "w")
        s = self.container.add_stream(self.opt.vcodec, rate=self.opt.fps,
                                      options={"crf": str(self.opt.crf), "g": str(self.opt.gop)})
        s.height, s.width = self.hw
        s.pix_fmt = self.opt.pix_fmt
        self.stream, self.frames = s, 0

    def close(self) -> None:
        if self.container is not None:
            for packet in self.stream.encode():
                self.container.mux(packet)
            self.container.close()
            self.container = None

    def add_episode(self, frames: list[np.ndarray]) -> dict:
        """Encode one episode's frames; returns its videos/<key>/... episode columns."""
        if self.container is not None and self.path().stat().st_size > self.opt.video_file_mb * 1e6:
            self.close()
            self.pos.advance()
        if self.container is None:
            self._open()
        start = self.frames
        for img in frames:
            vf = av.VideoFrame.from_ndarray(img, format="rgb24")
            vf.pts = self.frames
            for packet in self.stream.encode(vf):
                self.container.mux(packet)
            self.frames += 1
        pre = f"videos/{self.key}/"
        return {pre + "chunk_index": self.pos.chunk, pre + "file_index": self.pos.file,
                pre + "from_timestamp": start / self.opt.fps, pre + "to_timestamp": self.frames / self.opt.fps}


def _fixed(rows: np.ndarray) -> pa.FixedSizeListArray:
    return pa.FixedSizeListArray.from_arrays(pa.array(rows.astype(np.float32).reshape(-1), pa.float32()), rows.shape[1])


def _camera_layout(catalog: EpisodeCatalog) -> dict[str, tuple[int, int]]:
    """Camera -> (H, W), the same for every episode (else an error naming the episode)."""
    refs = [r for r in catalog.episodes if r.num_steps]
    if not refs:
        raise ValueError("catalog: no non-empty episodes to export")
    first = catalog.episode(catalog.episodes.index(refs[0]))
    layout = {c: first.frame(c, 0).shape[:2] for c in first.cameras}
    for r in refs:
        if set(r.cameras) != set(layout):
            raise EpisodeFormatError(f"{r.path}: cameras {sorted(r.cameras)} differ from {sorted(layout)}; "
                                     f"export stores with the same cameras together")
    bad = {c: hw for c, hw in layout.items() if hw[0] % 2 or hw[1] % 2}
    if bad:
        raise EpisodeFormatError(f"cameras {bad}: yuv420p video needs even height and width")
    return layout


def export_lerobot(catalog: EpisodeCatalog, out: str | Path, options: ExportOptions = ExportOptions(),
                   progress: bool = True) -> dict:
    """Write ``catalog`` as a LeRobot v3.0 dataset into ``out`` (must not exist or be empty). Returns a report:
    episodes, frames, bytes, seconds, files."""
    out, opt, t0 = Path(out), options, time.monotonic()
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"out: {out} exists and is not empty")
    layout = _camera_layout(catalog)
    keys = {c: F.IMAGE_KEY.format(camera=c) for c in sorted(layout)}
    videos = {c: _VideoStream(out, keys[c], layout[c], opt) for c in keys}
    tasks: dict[str, int] = {}
    data_pos, writer, data_bytes, index = _Rolling(opt.chunks_size), None, 0, 0
    rows, all_q, all_a, img_stats = [], [], [], {k: [] for k in keys.values()}
    eps = [e for e, r in enumerate(catalog.episodes) if r.num_steps]
    for ep_index, e in enumerate(tqdm(eps, desc="export", unit="ep", disable=not progress)):
        ep: Episode = catalog.episode(e)
        n = len(ep)
        task_idx = np.array([tasks.setdefault(s, len(tasks)) for s in ep.instruction], np.int64)
        if writer is not None and data_bytes > opt.data_file_mb * 1e6:
            writer.close()
            writer, data_bytes = None, 0
            data_pos.advance()
        if writer is None:
            path = out / F.DATA_PATH.format(chunk_index=data_pos.chunk, file_index=data_pos.file)
            path.parent.mkdir(parents=True, exist_ok=True)
        cols = {F.STATE_KEY: ep.q, F.ACTION_KEY: ep.action, "intervention": ep.intervention,
                "timestamp": (np.arange(n) / opt.fps).astype(np.float32), "frame_index": np.arange(n),
                "episode_index": np.full(n, ep_index), "index": np.arange(index, index + n), "task_index": task_idx}
        table = pa.table({k: _fixed(v) if v.ndim == 2 else pa.array(v) for k, v in cols.items()})
        if writer is None:
            writer = pq.ParquetWriter(path, table.schema)
        writer.write_table(table)
        data_bytes += table.nbytes
        row = {"episode_index": ep_index, "tasks": list(dict.fromkeys(ep.instruction)), "length": n,
               "source": ep.source, "data/chunk_index": data_pos.chunk, "data/file_index": data_pos.file,
               "dataset_from_index": index, "dataset_to_index": index + n,
               "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        stats = {k: F.array_stats(v.reshape(n, -1)) for k, v in cols.items()}
        for c, key in keys.items():
            frames = [ep.frame(c, t) for t in range(n)]
            row |= videos[c].add_episode(frames)
            sampled = np.stack(frames[::opt.image_stats_every])
            hist = F.pixel_histogram(sampled)
            stats[key] = F.image_stats(hist, len(sampled))
            img_stats[key].append((hist, len(sampled)))
        row |= {f"stats/{k}/{s}": np.asarray(v).tolist() for k, st in stats.items() for s, v in st.items()}
        rows.append(row)
        all_q.append(ep.q)
        all_a.append(ep.action)
        index += n
        catalog.release(e)  # an export streams: memory stays flat
    writer.close()
    for v in videos.values():
        v.close()
    ep_path = out / F.EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), ep_path)
    pq.write_table(F.tasks_table(list(tasks)), out / F.TASKS_PATH)
    stats = _dataset_stats(rows, np.concatenate(all_q), np.concatenate(all_a), img_stats, opt.fps)
    (out / F.STATS_PATH).write_text(json.dumps(F.jsonable(stats), indent=1))
    info = _info(opt, layout, keys, videos, len(rows), index, len(tasks))
    (out / F.INFO_PATH).write_text(json.dumps(info, indent=2))
    files = [p for p in out.rglob("*") if p.is_file()]
    return {"episodes": len(rows), "frames": index, "bytes": sum(p.stat().st_size for p in files),
            "video_bytes": sum(p.stat().st_size for p in files if p.suffix == ".mp4"),
            "seconds": time.monotonic() - t0, "files": len(files), "cameras": list(keys)}


def _dataset_stats(rows: list[dict], q: np.ndarray, a: np.ndarray, img_stats: dict, fps: int) -> dict:
    """Vectors over every frame; images over every ``image_stats_every``-th frame of each episode (pixel
    histograms summed over episodes, so the pooled quantiles are exact, not averaged per episode)."""
    lengths = [r["length"] for r in rows]
    frame_index = np.concatenate([np.arange(k) for k in lengths]).astype(np.float64)[:, None]
    out = {F.STATE_KEY: F.array_stats(q), F.ACTION_KEY: F.array_stats(a),
           "timestamp": F.array_stats(frame_index / fps), "frame_index": F.array_stats(frame_index),
           "index": F.array_stats(np.arange(len(q), dtype=np.float64)[:, None]),
           "episode_index": F.array_stats(np.repeat(np.arange(len(rows)), lengths)[:, None])}
    for key, per_ep in img_stats.items():  # exact over the sampled frames: histograms add up
        out[key] = F.image_stats(sum(h for h, _ in per_ep), sum(k for _, k in per_ep))
    return out


def _info(opt: ExportOptions, layout, keys, videos, episodes: int, frames: int, tasks: int) -> dict:
    features = {F.STATE_KEY: F.vector_feature(list(NAMES)), F.ACTION_KEY: F.vector_feature(list(NAMES)),
                "intervention": {"dtype": "bool", "shape": [1], "names": None}}
    for c, key in keys.items():
        codec = av.codec.Codec(opt.vcodec, "w").canonical_name
        features[key] = F.video_feature(*layout[c], opt.fps, codec, opt.pix_fmt)
    features |= F.INDEX_FEATURES
    return {"codebase_version": F.CODEBASE_VERSION, "robot_type": opt.robot_type, "total_episodes": episodes,
            "total_frames": frames, "total_tasks": tasks, "chunks_size": opt.chunks_size,
            "data_files_size_in_mb": opt.data_file_mb, "video_files_size_in_mb": opt.video_file_mb,
            "fps": opt.fps, "splits": {"train": f"0:{episodes}"}, "data_path": F.DATA_PATH,
            "video_path": F.VIDEO_PATH if keys else None, "features": features}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.data export",
                                description="Export episode stores to the LeRobot dataset v3.0 layout.")
    p.add_argument("stores", nargs="+", type=Path, help="episode store folders (with dataset.json)")
    p.add_argument("--out", type=Path, required=True, help="output folder (must not exist or be empty)")
    p.add_argument("--crf", type=int, default=ExportOptions.crf, help="x264 quality, 0 (lossless) .. 51")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    try:
        report = export_lerobot(EpisodeCatalog.open(args.stores), args.out, ExportOptions(crf=args.crf),
                                progress=not args.no_progress)
    except (FileNotFoundError, FileExistsError, ValueError) as e:
        p.error(str(e))
    print(json.dumps(report, indent=2))
    return 0
