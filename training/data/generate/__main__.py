"""python -m training.data.generate --source HT --task pick_place --episodes N [--shard I/K | --workers W |
--engine ray --shards K] --out STORE

Generates the jobs 0..N-1 of one (source, task) into the episode store STORE: in this process (``--shard``, default
0/1), as W local shard processes (``--workers``), or as K Ray tasks (``--engine ray``). Seeded and resumable:
running the same command again finishes what a killed run left and redoes nothing complete. The last stdout line
is one JSON object (the summary).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402

from shared.episodes import EpisodeStore  # noqa: E402
from services.robot_sim.tasks.variation import OperatorVariation  # noqa: E402
from training.data.generate.hb import PRIMITIVES  # noqa: E402
from training.data.generate.shards import Shard, run_local, run_shard  # noqa: E402
from training.data.generate.sources import BROAD, DEFAULT_EPISODES, GenConfig, check_job  # noqa: E402


def _hw(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--hw: expected HxW (e.g. 96x128), got {text!r}") from None
    return h, w


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m training.data.generate", description=__doc__.split("\n\n")[0])
    p.add_argument("--source", required=True, choices=("HB", "HT", "G", "R"))
    p.add_argument("--task", default=None, help="pick_place | open_box (HB: broad, the default)")
    p.add_argument("--episodes", type=int, default=None, help="jobs of this (source, task); default: "
                   + ", ".join(f"{k} {v}" for k, v in DEFAULT_EPISODES.items()))
    p.add_argument("--out", required=True, help="the episode store (created)")
    p.add_argument("--shard", type=Shard.parse, default=Shard(0, 1), help="I/K: run shard I of K here")
    p.add_argument("--workers", type=int, default=1, help="local shard processes (one per core)")
    p.add_argument("--engine", choices=("local", "ray"), default="local")
    p.add_argument("--shards", type=int, default=None, help="Ray: shards (tasks); default: --workers")
    p.add_argument("--ray-address", default=None, help="Ray: an existing cluster ('auto'); default: a local one")
    p.add_argument("--seed", type=int, default=0, help="base seed")
    p.add_argument("--hw", type=_hw, default=(96, 128), help="image size HxW")
    p.add_argument("--primitives", default=",".join(PRIMITIVES), help="HB: comma-separated, of "
                   + ", ".join(PRIMITIVES))
    p.add_argument("--no-defects", action="store_true", help="do not inject recording defects")
    p.add_argument("--no-variation", action="store_true", help="R / HT / G: play the expert's plan as written (no "
                   "operator-like pace, pauses and free-space offsets)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--discard-partials", action="store_true", help="first delete unfinished episode folders left "
                   "by killed runs (only while no other generator writes into --out)")
    a = p.parse_args(argv)
    a.task = a.task or (BROAD if a.source == "HB" else "pick_place")
    try:
        check_job(a.source, a.task)
    except ValueError as e:
        p.error(str(e))
    a.primitives = tuple(v for v in a.primitives.split(",") if v)
    bad = [v for v in a.primitives if v not in PRIMITIVES]
    if bad or not a.primitives:
        p.error(f"--primitives: unknown {bad}; valid: {', '.join(PRIMITIVES)}")
    a.episodes = DEFAULT_EPISODES[a.source] if a.episodes is None else a.episodes
    if a.episodes < 0 or a.workers < 1:
        p.error("--episodes must be >= 0 and --workers >= 1")
    return a


def main(argv=None) -> int:
    a = parse(argv)
    cfg = GenConfig(hw=a.hw, seed=a.seed, defects=not a.no_defects, primitives=a.primitives,
                    variation=None if a.no_variation else OperatorVariation())
    common = (a.out, a.source, a.task, a.episodes)
    discarded = EpisodeStore(a.out).discard_partials() if a.discard_partials else 0
    if a.engine == "ray":
        from training.data.generate.ray_engine import run_ray  # noqa: PLC0415 (optional engine, imports ray)

        results = run_ray(*common, a.shards or a.workers, cfg, address=a.ray_address, num_cpus=a.workers)
        summary = {"engine": "ray", "shards": [{k: r[k] for k in ("returncode", "node")} for r in results]}
        ok = all(r["returncode"] == 0 for r in results)
    elif a.workers > 1:
        codes = run_local(*common, a.workers, cfg, progress=not a.no_progress)
        summary, ok = {"engine": "local", "workers": a.workers, "returncodes": codes}, all(c == 0 for c in codes)
    else:
        summary, ok = run_shard(*common, a.shard, cfg, progress=not a.no_progress), True
    print(json.dumps({"source": a.source, "task": a.task, "episodes": a.episodes, "out": str(a.out),
                      "discarded_partials": discarded, **summary}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
