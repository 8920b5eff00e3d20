"""The paper's dataset table for our episode stores (EgoWild's: episodes, hours, unique task descriptions, object
categories, mean cumulative head rotation 15.93 deg/s), per source and in total, as Markdown and JSON.

    python -m training.data stats data/hb data/ht data/glove data/robot [--json table.json]

Read from each episode: its steps (length, per-step instruction) and meta.json, where a key is looked up in the
meta and then in ``meta["recording"]`` (the raw recording's meta, which the human-data converter keeps):
  - object categories: ``object_categories`` (names), else ``objects`` (names, or dicts with a ``category`` or
    ``shape``);
  - head rotation: ``head_rotation_deg`` (cumulative degrees over the episode), else ``head_rotation_deg_per_s``,
    else the raw signals beside the steps (``meta["signals"]``, default ``signals.parquet``) when they hold
    ``head_quat`` (w, x, y, z per step) and ``video_t`` [s]; N/A without any (robot episodes).
The rotation rate of a set of episodes is their summed cumulative rotation over their summed duration.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from shared.episodes import SOURCES
from training.data.catalog import EpisodeCatalog, EpisodeRef

SIGNALS_FILE = "signals.parquet"  # the converter's raw signals beside steps.parquet


def cumulative_rotation_deg_per_s(quat: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Head orientations (M, 4) w,x,y,z at times t (M,) -> (cumulative rotation [deg], duration [s]): the sum of
    the angles between consecutive orientations, 2 acos |<q_i, q_i+1>|."""
    q = np.asarray(quat, np.float64)
    t = np.asarray(t, np.float64)
    if q.ndim != 2 or q.shape[1] != 4 or t.shape != (len(q),):
        raise ValueError(f"head_quat: expected (M, 4) with video_t (M,), got {q.shape} and {t.shape}")
    if len(q) < 2:
        return 0.0, 0.0
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    dots = np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0.0, 1.0)
    return float(np.degrees(2 * np.arccos(dots)).sum()), float(t[-1] - t[0])


def _lookup(meta: dict, key: str):
    rec = meta.get("recording")
    return meta.get(key, rec.get(key) if isinstance(rec, dict) else None)


def _categories(meta: dict) -> set[str]:
    cats = _lookup(meta, "object_categories")
    if cats is None:
        objs = _lookup(meta, "objects") or ()
        cats = [o.get("category", o.get("shape")) if isinstance(o, dict) else o for o in objs]
    return {str(c) for c in cats if c}


def _head_rotation(ref: EpisodeRef, fps: float) -> tuple[float, float] | None:
    """(cumulative deg, duration s) of one episode, or None when it records no head motion."""
    duration = ref.num_steps / fps
    if (deg := _lookup(ref.meta, "head_rotation_deg")) is not None:
        return float(deg), duration
    if (rate := _lookup(ref.meta, "head_rotation_deg_per_s")) is not None:
        return float(rate) * duration, duration
    signals = ref.path / str(ref.meta.get("signals", SIGNALS_FILE))
    if signals.is_file():
        names = pq.read_schema(signals).names
        if "head_quat" in names and "video_t" in names:
            t = pq.read_table(signals, columns=["head_quat", "video_t"])
            quat = np.array(t.column("head_quat").to_pylist(), np.float64)
            return cumulative_rotation_deg_per_s(quat, t.column("video_t").to_numpy())
    return None


def dataset_table(catalog: EpisodeCatalog) -> dict:
    """{"sources": {source: row}, "total": row}; a row: episodes, frames, hours, unique_instructions,
    object_categories, head_rotation_deg_per_s (None = N/A)."""
    groups: dict[str, dict] = {}
    for ref in catalog.episodes:
        fps = float(catalog.stores[ref.store].info.get("fps", 30.0))
        g = groups.setdefault(ref.source, {"episodes": 0, "frames": 0, "seconds": 0.0, "instructions": set(),
                                           "categories": set(), "rot_deg": 0.0, "rot_s": 0.0})
        g["episodes"] += 1
        g["frames"] += ref.num_steps
        g["seconds"] += ref.num_steps / fps
        steps = pq.read_table(ref.path / "steps.parquet", columns=["instruction"]).column("instruction")
        g["instructions"] |= set(steps.to_pylist()) | ({ref.instruction} if ref.instruction else set())
        g["categories"] |= _categories(ref.meta)
        rot = _head_rotation(ref, fps)
        if rot is not None:
            g["rot_deg"] += rot[0]
            g["rot_s"] += rot[1]

    def row(gs: list[dict]) -> dict:
        instr = set().union(*(g["instructions"] for g in gs)) - {""}
        cats = set().union(*(g["categories"] for g in gs))
        rot_s = sum(g["rot_s"] for g in gs)
        return {"episodes": sum(g["episodes"] for g in gs), "frames": sum(g["frames"] for g in gs),
                "hours": sum(g["seconds"] for g in gs) / 3600.0, "unique_instructions": len(instr),
                "object_categories": len(cats),
                "head_rotation_deg_per_s": sum(g["rot_deg"] for g in gs) / rot_s if rot_s > 0 else None}

    order = [s for s in SOURCES if s in groups]
    return {"sources": {s: row([groups[s]]) for s in order}, "total": row([groups[s] for s in order])}


def to_markdown(table: dict) -> str:
    head = ("| Source | Episodes | Hours | Frames | Unique instructions | Object categories | Head rotation (°/s) |\n"
            "|---|---:|---:|---:|---:|---:|---:|")
    lines = [head]
    for name, r in [*table["sources"].items(), ("Total", table["total"])]:
        rot = "N/A" if r["head_rotation_deg_per_s"] is None else f"{r['head_rotation_deg_per_s']:.2f}"
        lines.append(f"| {name} | {r['episodes']:,} | {r['hours']:.3f} | {r['frames']:,} | "
                     f"{r['unique_instructions']:,} | {r['object_categories']:,} | {rot} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.data stats",
                                description="The dataset table (paper's EgoWild table) of episode stores.")
    p.add_argument("stores", nargs="+", type=Path, help="episode store folders (with dataset.json)")
    p.add_argument("--json", type=Path, default=None, help="also write the table as JSON to this file")
    args = p.parse_args(argv)
    try:
        catalog = EpisodeCatalog.open(args.stores)
    except (FileNotFoundError, ValueError) as e:
        p.error(f"stores: {e}")
    table = dataset_table(catalog)
    print(to_markdown(table))
    if args.json is not None:
        args.json.write_text(json.dumps(table, indent=2))
    return 0
