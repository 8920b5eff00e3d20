"""Lock-step evaluation throughput: one process against ``--workers`` worker processes, same seeds, same run.

    .venv/bin/python bench/eval_workers.py [--checkpoint models/policy-default.safetensors] [--episodes 4]
        [--max-steps 60] [--workers 2] [--task open_box]

Each worker is a process with its own MuJoCo robot and policy at one torch thread, so the speed-up is bounded by
the free cores (two here, a GPU machine's 16 on a lent device) minus the workers' start-up (loading the model and
the scene, included). The episodes must be identical either way (checked; the run fails otherwise). Last line:
one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, whatever the installed packages
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from training.eval.lockstep import LockstepOptions, evaluate_lockstep  # noqa: E402
from training.eval.report import eval_seeds  # noqa: E402
from training.threads import set_torch_threads  # noqa: E402


def timed(ckpt: str, task: str, seeds: list[int], opts: LockstepOptions, workers: int) -> tuple[float, dict]:
    t0 = time.perf_counter()
    report = evaluate_lockstep(ckpt, task, seeds, options=opts, device="cpu", workers=workers)
    return time.perf_counter() - t0, report


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default="models/policy-default.safetensors")
    p.add_argument("--task", default="open_box")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--max-steps", type=int, default=60)
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args(argv)
    set_torch_threads(1)
    seeds, opts = eval_seeds(a.episodes), LockstepOptions(max_steps=a.max_steps)
    one_s, one = timed(a.checkpoint, a.task, seeds, opts, 1)
    par_s, par = timed(a.checkpoint, a.task, seeds, opts, a.workers)
    strip = [[{k: v for k, v in e.items() if k != "wall_s"} for e in r["episodes"]] for r in (one, par)]
    if strip[0] != strip[1]:
        raise SystemExit("the parallel episodes differ from the single-process ones")
    steps = sum(e["steps"] for e in one["episodes"])
    print(f"{a.episodes} episodes x {a.max_steps} steps of {a.task}, {a.checkpoint}; {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}")
    print(f"  one process:  {one_s:.1f} s ({steps / one_s:.1f} control steps/s)")
    print(f"  {a.workers} workers:    {par_s:.1f} s ({steps / par_s:.1f} control steps/s), identical episodes")
    result = {"episodes": a.episodes, "steps": steps, "workers": a.workers, "one_process_s": round(one_s, 2),
              "workers_s": round(par_s, 2), "speedup": round(one_s / par_s, 3),
              "steps_per_s_one": round(steps / one_s, 2), "steps_per_s_workers": round(steps / par_s, 2),
              "load_1min": round(os.getloadavg()[0], 2)}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
