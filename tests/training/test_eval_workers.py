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
