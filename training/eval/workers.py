"""Lock-step episodes in parallel worker processes, one core each: ``python -m training.eval.workers`` is the worker.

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
import os
import selectors
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict


def _spawn(config: dict) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "training.eval.workers"], stdin=subprocess.PIPE,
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


def _exit_with_parent(interval_s: float = 0.5) -> None:
    """A daemon thread that ends this worker when its parent is gone (killed mid-episode, the worker would
    otherwise finish the episode first)."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(interval_s)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def main() -> int:
    """The worker: protocol on the real stdout; everything else anything prints goes to stderr."""
    _exit_with_parent()
    out = os.fdopen(os.dup(sys.stdout.fileno()), "w", buffering=1)
    sys.stdout = sys.stderr
    os.dup2(sys.stderr.fileno(), 1)  # C-level prints (renderers, oneDNN) must not reach the protocol
    cfg = json.loads(sys.stdin.readline() or "{}")
    try:
        from training.eval.lockstep import LockstepEvaluator, LockstepOptions  # noqa: PLC0415
        from training.threads import set_torch_threads  # noqa: PLC0415

        set_torch_threads(cfg.get("threads"))
        ev = LockstepEvaluator(cfg["policy"], cfg["task"], objects=cfg["objects"],
                               options=LockstepOptions(**cfg["options"]), device=cfg["device"],
                               noise_seed=cfg.get("noise_seed", 0))
    except Exception as e:  # noqa: BLE001 -- reported to the parent, which raises it
        out.write(json.dumps({"ready": False, "error": f"{type(e).__name__}: {e}"}) + "\n")
        return 1
    out.write(json.dumps({"ready": True}) + "\n")
    with ev:
        for line in sys.stdin:
            try:
                seed = int(json.loads(line)["seed"])
            except (ValueError, KeyError, TypeError) as e:
                out.write(json.dumps({"seed": None, "error": f"bad request {line[:100]!r}: {e}"}) + "\n")
                return 1
            try:
                out.write(json.dumps({"seed": seed, "record": ev.episode(seed)}) + "\n")
            except Exception as e:  # noqa: BLE001
                out.write(json.dumps({"seed": seed, "error": f"{type(e).__name__}: {e}"}) + "\n")
                return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
