"""``python -m training.eval``: evaluate a policy checkpoint (or the scripted expert) on seeded sim episodes.

    python -m training.eval --checkpoint runs/policy/policy.safetensors --task open_box --episodes 20 \\
        [--seed-base 100000] [--objects seen|unseen] [--evaluator lockstep|services] [--out DIR] [--workers N]
    python -m training.eval --expert --task open_box --episodes 5 --objects unseen   # the reference row

Writes ``eval.json`` and ``eval.md`` into ``--out`` (default ``runs/eval/<task>-<objects>-<evaluator>``) and prints
one JSON line last (the aggregate and the paths). Resumable: each finished episode goes to ``--out``'s
``episodes.jsonl``, and a rerun with the same checkpoint (by content) and settings reuses the seeds it has, so a
killed run, or one widened to more seeds, runs only what is missing (``--fresh`` sets the old journal aside). Seeds are ``--seed-base`` .. ``--seed-base + episodes - 1``; the
default base 100000 keeps them off the data generators' seeds (jobs 0..N-1 on base seed 0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from services.robot_sim.tasks import task_names
from services.robot_sim.tasks.object_sets import OBJECT_SETS
from training.eval.lockstep import LockstepOptions, evaluate_lockstep
from training.eval.policies import EXPERT
from training.eval.journal import set_aside
from training.eval.report import DEFAULT_SEED_BASE, EVALUATORS, eval_seeds, print_progress, write_report
from training.eval.services import ServicesOptions, evaluate_services
from training.policy.model import check_noise_scale
from training.threads import set_torch_threads, thread_count


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m training.eval", description=__doc__.split("\n\n")[0])
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument("--checkpoint", type=Path, help="policy checkpoint (.safetensors)")
    who.add_argument("--expert", action="store_true", help="evaluate the scripted expert (lock-step only)")
    ap.add_argument("--task", default="open_box", choices=task_names())
    ap.add_argument("--episodes", type=int, default=10, help="number of seeded episodes (default 10)")
    ap.add_argument("--seed-base", type=int, default=DEFAULT_SEED_BASE, help="first episode seed (default 100000)")
    ap.add_argument("--objects", default="seen", choices=OBJECT_SETS, help="object set (unseen: held-out objects)")
    ap.add_argument("--evaluator", default="lockstep", choices=EVALUATORS)
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/eval/<task>-<objects>-<ev>)")
    ap.add_argument("--max-steps", type=int, default=None, help="cut episodes to this many steps (default: task's)")
    ap.add_argument("--cadence", default=LockstepOptions.cadence, choices=("asap", "every_k"))
    ap.add_argument("--every-k", type=int, default=LockstepOptions.every_k)
    ap.add_argument("--latency-ticks", type=int, default=LockstepOptions.latency_ticks,
                    help="lock-step: a chunk arrives this many ticks after its observation's next tick")
    ap.add_argument("--image-format", default=LockstepOptions.image_format, choices=("jpeg", "png", "raw"),
                    help="lock-step: the bus codec applied to observations")
    ap.add_argument("--noise-scale", type=float, default=LockstepOptions.noise_scale,
                    help="the policy's flow-matching start noise x this (1: as trained; 0: deterministic)")
    ap.add_argument("--fresh", action="store_true",
                    help="do not reuse the episodes in --out's journal (it is renamed, not deleted)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    ap.add_argument("--torch-threads", type=thread_count, default=1, help="torch CPU threads (1, as the inference service)")
    ap.add_argument("--workers", type=thread_count, default=1,
                    help="episodes at once: lock-step worker processes (one core each; the same results) or services "
                         "stacks side by side (each router + robot_sim + inference; they share the machine's time)")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    a = ap.parse_args(argv)
    if a.expert and a.evaluator == "services":
        ap.error("--expert: the scripted expert runs in the lock-step evaluator only (the inference service "
                 "serves checkpoints)")
    if a.checkpoint is not None and not a.checkpoint.is_file():
        ap.error(f"--checkpoint: {a.checkpoint} does not exist")
    for flag, v, low in (("--episodes", a.episodes, 1), ("--seed-base", a.seed_base, 0), ("--every-k", a.every_k, 1),
                         ("--latency-ticks", a.latency_ticks, 0)):
        if v < low:
            ap.error(f"{flag}: must be >= {low}, got {v}")
    if a.max_steps is not None and a.max_steps < 1:
        ap.error(f"--max-steps: must be >= 1, got {a.max_steps}")
    try:
        check_noise_scale(a.noise_scale)  # the model's own check (also refuses nan)
    except ValueError:
        ap.error(f"--noise-scale: must be in [0, 10], got {a.noise_scale}")
    if a.expert and a.noise_scale != 1.0:
        ap.error("--noise-scale: the scripted expert samples no noise")
    set_torch_threads(a.torch_threads)
    seeds = eval_seeds(a.episodes, a.seed_base)
    out = a.out or Path("runs/eval") / f"{a.task}-{a.objects}-{a.evaluator}"
    if a.fresh:
        set_aside(out)
    t0 = time.perf_counter()
    if a.evaluator == "lockstep":
        opts = LockstepOptions(cadence=a.cadence, every_k=a.every_k, latency_ticks=a.latency_ticks,
                               max_steps=a.max_steps, image_format=a.image_format, noise_scale=a.noise_scale)
        report = evaluate_lockstep(EXPERT if a.expert else str(a.checkpoint), a.task, seeds, objects=a.objects,
                                   options=opts, device=a.device, progress=print_progress, journal_dir=out,
                                   workers=a.workers)
    else:
        opts = ServicesOptions(cadence=a.cadence, every_k=a.every_k, max_steps=a.max_steps, device=a.device,
                               torch_threads=a.torch_threads, noise_scale=a.noise_scale)
        report = evaluate_services(a.checkpoint, a.task, seeds, objects=a.objects, options=opts,
                                   progress=print_progress, journal_dir=out, workers=a.workers)
    report["wall_s"] = round(time.perf_counter() - t0, 3)  # start-up included, reused episodes not
    js, md = write_report(report, out)
    print(json.dumps({k: report[k] for k in ("evaluator", "task", "objects", "checkpoint", "policy_id", "episodes_n",
                                             "mean_score", "success_rate", "wall_s")}
                     | {"eval_json": str(js), "eval_md": str(md)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
