"""Lock-step episodes in parallel worker processes, one core each: the parent's side (the worker process is
``python -m training.eval.worker``).

A lock-step episode depends only on its seed (tested: a seed run inside a sequence equals the seed run alone), so
seeds can be spread over processes and the results are the same as one process gives. Each worker is its own OS
process with its own MuJoCo robot and its own copy of the policy (a checkpoint file or the scripted expert: an
in-memory policy cannot be sent), torch at the parent's thread count. Parent and workers speak JSON lines over the
workers' stdin / stdout -- nothing is pickled:

    parent -> worker   {"policy": ..., "task": ..., "objects": ..., "options": {...}, "device": ..., "threads": N}
    worker -> parent   {"ready": true}
    parent -> worker   {"seed": S}                  (one at a time; the next once its result is back)
    worker -> parent   {"seed": S, "record": {...}} or {"seed": S, "error": "..."}

A worker whose parent dies exits within half a second, mid-episode too (it watches its parent); the parent kills its
workers when it stops, also on an error (which names the seed and the worker's message).
"""

from __future__ import annotations

import json
import selectors
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict


def _spawn(config: dict) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "training.eval.worker"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, bufsize=1)
    proc.stdin.write(json.dumps(config) + "\n")
    proc.stdin.flush()
    return proc


def _read(proc: subprocess.Popen) -> dict:
    line = proc.stdout.readline()
    if not line:
        raise RuntimeError(f"eval worker {proc.pid} exited (code {proc.wait()}) without an answer; see its stderr")
    try:
        msg = json.loads(line)
    except json.JSONDecodeError:
        raise RuntimeError(f"eval worker {proc.pid} wrote a line that is not JSON: {line[:200]!r}") from None
    if not isinstance(msg, dict):
        raise RuntimeError(f"eval worker {proc.pid} wrote {msg!r}, not an object")
    return msg


def run_parallel(config: dict, seeds: Sequence[int], workers: int,
                 on_record: Callable[[dict], None]) -> None:
    """Run ``seeds`` over ``workers`` worker processes configured by ``config`` (the first protocol line);
    ``on_record(record)`` in the parent as each episode finishes (completion order)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        return
    procs = [_spawn(config) for _ in range(min(workers, len(seeds)))]
    try:
        for p in procs:
            msg = _read(p)
            if not msg.get("ready"):
                raise RuntimeError(f"eval worker {p.pid} failed to start: {msg.get('error', msg)}")
        todo, busy = list(seeds), {}
        sel = selectors.DefaultSelector()
        for p in procs:
            sel.register(p.stdout, selectors.EVENT_READ, p)

        def send(p):
            seed = todo.pop(0)
            busy[p.pid] = seed
            p.stdin.write(json.dumps({"seed": seed}) + "\n")
            p.stdin.flush()

        for p in procs:
            send(p)
        while busy:
            for key, _ in sel.select():
                p = key.data
                msg = _read(p)
                seed = busy.pop(p.pid, None)
                if "error" in msg or msg.get("seed") != seed or not isinstance(msg.get("record"), dict):
                    raise RuntimeError(f"eval worker {p.pid}, seed {seed}: {msg.get('error', msg)}")
                on_record(msg["record"])
                if todo:
                    send(p)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
            for f in (p.stdin, p.stdout):
                try:
                    f.close()
                except OSError:
                    pass


def worker_config(policy: str, task: str, objects: str, options, device: str, threads: int | None,
                  noise_seed: int = 0) -> dict:
    """The first protocol line for ``training.eval.lockstep.LockstepEvaluator`` workers."""
    return {"policy": str(policy), "task": task, "objects": objects, "options": asdict(options), "device": device,
            "threads": threads, "noise_seed": int(noise_seed)}
