"""Sim data generation throughput, per source: frames per second (30 Hz timeline steps committed per wall second,
one process, everything included: the expert's physics for HT/G/R, rendering, defects, curation, retargeting,
JPEG writing) and bytes on disk per hour of data (an episode folder's bytes / its duration).

    .venv/bin/python bench/datagen.py [--jobs 1] [--hw 96x128] [--sources HB,HT,G,R] [--task pick_place]

Rendering dominates (a 96x128 frame per camera per step; G and R have three cameras, HB and HT one). Default:
one job per source at 96x128, under a minute on two cores. Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, whatever the installed packages
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from shared.episodes import EpisodeStore  # noqa: E402
from training.data.generate.sources import BROAD, GenConfig, run_job  # noqa: E402


def folder_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def bench_source(root: Path, source: str, task: str, jobs: int, cfg: GenConfig) -> dict:
    store = EpisodeStore(root / source)
    t0 = time.perf_counter()
    paths = [p for i in range(jobs) for p in run_job(store, source, task if source != "HB" else BROAD, i, cfg)]
    wall = time.perf_counter() - t0
    frames = sum(store.load(int(p.name.split("_")[-1])).meta["num_steps"] for p in paths)
    size = sum(folder_bytes(p) for p in paths)
    hours = frames / store.info["fps"] / 3600.0
    cams = len(store.load(int(paths[0].name.split("_")[-1])).cameras) if paths else 0
    return {"source": source, "jobs": jobs, "episodes": len(paths), "frames": frames, "cameras": cams,
            "wall_s": round(wall, 2), "fps": round(frames / wall, 2) if wall else None,
            "bytes_per_hour": int(size / hours) if hours else None,
            "gb_per_hour": round(size / hours / 1e9, 3) if hours else None}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=1, help="jobs per source")
    p.add_argument("--hw", default="96x128")
    p.add_argument("--sources", default="HB,HT,G,R")
    p.add_argument("--task", default="pick_place", help="HT / G / R task")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    h, w = (int(v) for v in a.hw.split("x"))
    cfg = GenConfig(hw=(h, w), seed=a.seed)
    rows = []
    with tempfile.TemporaryDirectory(prefix="datagen-bench-") as tmp:
        for source in a.sources.split(","):
            row = bench_source(Path(tmp), source, a.task, a.jobs, cfg)
            rows.append(row)
            print(f"{source:>2}: {row['frames']:5d} frames x {row['cameras']} cameras in {row['wall_s']:6.1f} s "
                  f"= {row['fps']} fps, {row['gb_per_hour']} GB / hour of data", flush=True)
    out = {"bench": "datagen", "hw": [h, w], "task": a.task, "cpu_count": os.cpu_count(),
           "machine": platform.machine(), "per_source": rows}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
