"""The lock-step evaluation worker process (``python -m training.eval.worker``), spawned by
``training.eval.workers.run_parallel``; the protocol is in that module's docstring."""

from __future__ import annotations

import json
import os
import sys
import threading
import time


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
