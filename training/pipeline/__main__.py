"""python -m training.pipeline [run|ablation] --task open_box [--config cpu] [--data-root data] [--out runs/pipeline]

``run`` (the default): data -> stage 1 -> GeoFormer alignment -> stage 2 -> DAgger -> stage 3 -> evaluation, each
step resumable (run the same command again to go on); ``--steps`` picks some. ``ablation``: the rows of the
co-training ablation (training.pipeline.ablation), each a pipeline run under --out. Last stdout line: one JSON.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from training.pipeline.ablation import ROWS, run_ablation
from training.pipeline.config import get_pipeline_config, pipeline_config_names
from training.pipeline.run import STEPS, run_pipeline
from training.threads import set_torch_threads, thread_count


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m training.pipeline", description=__doc__.split("\n\n")[0])
    p.add_argument("command", nargs="?", choices=("run", "ablation"), default="run")
    p.add_argument("--task", default="open_box", choices=("open_box", "pick_place"))
    p.add_argument("--config", default="cpu", help="one of: " + ", ".join(pipeline_config_names()))
    p.add_argument("--data-root", default="data")
    p.add_argument("--out", default=None, help="default: runs/pipeline_<task> (ablation: runs/ablation_<task>)")
    p.add_argument("--steps", default=",".join(STEPS), help="run: comma-separated subset of " + ",".join(STEPS))
    p.add_argument("--rows", default=None, help="ablation: comma-separated subset of: " + " | ".join(ROWS))
    p.add_argument("--geoformer", default=None, help="GeoFormer checkpoint (default: the shipped model)")
    p.add_argument("--max-minutes", type=float, default=None, help="run: stop a training stage after this long")
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=thread_count, default=None, help="torch CPU threads for training, DAgger and evaluation "
                   "(default: torch's, one per core; 1 when other jobs share the cores)")
    p.add_argument("--train-seed", type=int, default=0,
                   help="seed of every training stage (default 0; another seed into another --out repeats a row)")
    p.add_argument("--dagger-episodes", type=int, default=None,
                   help="run: policy rollouts of the DAgger step (default: the config's; seeds already collected "
                        "into OUT/dagger are kept)")
    p.add_argument("--eval-workers", type=thread_count, default=1,
                   help="the eval step's lock-step episodes in this many processes (one core each; same results)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    try:
        a.cfg = get_pipeline_config(a.config)
        if a.train_seed:
            a.cfg = a.cfg.with_(train_seed=a.train_seed)
        if a.dagger_episodes is not None:
            if a.command != "run":
                raise ValueError("--dagger-episodes: run only (the ablation's rows share the config's DAgger budget)")
            a.cfg = a.cfg.with_(dagger_episodes=a.dagger_episodes)
    except (KeyError, ValueError) as e:
        p.error(str(e).strip("'\""))
    a.steps = [s for s in a.steps.split(",") if s]
    a.rows = None if a.rows is None else [r.strip() for r in a.rows.split(",") if r.strip()]
    a.out = a.out or f"runs/{'pipeline' if a.command == 'run' else 'ablation'}_{a.task}"
    return a


def main(argv=None) -> int:
    a = parse(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    set_torch_threads(a.threads)
    try:
        if a.command == "run":
            result = run_pipeline(a.cfg, a.task, a.data_root, a.out, steps=a.steps, geoformer=a.geoformer,
                                  device=a.device, max_minutes=a.max_minutes, progress=not a.no_progress,
                                  eval_workers=a.eval_workers)
        else:
            result = run_ablation(a.cfg, a.task, a.data_root, a.out, rows=a.rows, geoformer=a.geoformer,
                                  device=a.device, progress=not a.no_progress, eval_workers=a.eval_workers)
    except (ValueError, KeyError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
