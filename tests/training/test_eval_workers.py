"""Lock-step evaluation over worker processes: the same episodes as one process gives, journalled as they finish
(a rerun reuses them), and a worker's failure or a refused policy named clearly."""

from __future__ import annotations

import json

import pytest

from training.eval import EXPERT, LockstepEvaluator, LockstepOptions, evaluate_lockstep
from training.eval.workers import run_parallel, worker_config
from tests.training.eval_rig import one_thread, tiny_checkpoint  # noqa: F401 (fixture)

pytest.importorskip("mujoco")


def _strip(episodes):
    return [{k: v for k, v in e.items() if k != "wall_s"} for e in episodes]


def test_two_workers_give_the_single_process_episodes_and_journal_them(tmp_path, one_thread):
    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    seeds = [100000, 100001, 100002]
    opts = LockstepOptions(max_steps=10, latency_ticks=1)
    alone = evaluate_lockstep(str(ckpt), "open_box", seeds, options=opts, device="cpu")
    seen: list[int] = []
    par = evaluate_lockstep(str(ckpt), "open_box", seeds, options=opts, device="cpu", workers=2,
                            journal_dir=tmp_path / "ev", progress=lambda k, n, r: seen.append(k))
    assert _strip(par["episodes"]) == _strip(alone["episodes"])  # seed order, identical results
    assert par["seeds"] == seeds and sorted(seen) == [1, 2, 3] and par["settings"] == alone["settings"]
    lines = (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()
    assert sorted(json.loads(ln)["episode"]["seed"] for ln in lines) == seeds

    # a rerun over more seeds runs only the new one (one worker needed) and keeps the order
    more = evaluate_lockstep(str(ckpt), "open_box", [*seeds, 100003], options=opts, device="cpu", workers=2,
                             journal_dir=tmp_path / "ev")
    assert _strip(more["episodes"][:3]) == _strip(alone["episodes"]) and more["seeds"][-1] == 100003
    assert len((tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()) == 4


def test_the_expert_in_workers_and_refusals():
    report = evaluate_lockstep(EXPERT, "pick_place", [100000, 100001], workers=2)
    assert [e["success"] for e in report["episodes"]] == [True, True]
    with LockstepEvaluator(lambda batch: None, "pick_place", options=LockstepOptions(max_steps=2)) as ev:
        with pytest.raises(ValueError, match="workers: parallel workers load the policy from a checkpoint"):
            ev.run([100000], workers=2)
        with pytest.raises(ValueError, match="workers: must be an integer >= 1"):
            ev.run([100000], workers=0)


def test_a_worker_that_cannot_start_is_reported(tmp_path):
    cfg = worker_config(str(tmp_path / "missing.safetensors"), "open_box", "seen", LockstepOptions(), "cpu", 1)
    with pytest.raises(RuntimeError, match="failed to start"):
        run_parallel(cfg, [100000], 2, lambda r: None)


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    """kill -9 of the evaluating process mid-episode: its workers do not live on (each would hold a core for the
    rest of its episode, ~30 s here)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    script = tmp_path / "parent.py"
    script.write_text(
        "import torch\n"
        "from training.eval import evaluate_lockstep\n"
        "torch.set_num_threads(1)\n"
        f"evaluate_lockstep({str(ckpt)!r}, 'open_box', [100000, 100001, 100002, 100003], device='cpu', workers=2)\n")
    parent = subprocess.Popen([sys.executable, str(script)], cwd=os.getcwd())

    def running(pid):  # not a zombie
        try:
            return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    try:
        deadline, kids = time.monotonic() + 60, []
        while time.monotonic() < deadline and len(kids) < 2:  # both workers started
            time.sleep(0.2)
            out = subprocess.run(["pgrep", "-P", str(parent.pid)], capture_output=True, text=True).stdout
            kids = [int(p) for p in out.split()]
        assert len(kids) == 2, kids
        time.sleep(3.0)  # the workers are mid-episode (900 steps of an untrained policy)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline and any(running(k) for k in kids):
            time.sleep(0.1)
        alive = [k for k in kids if running(k)]
        for k in alive:
            os.kill(k, signal.SIGKILL)
        assert alive == [], f"workers {alive} outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
