"""The evaluation report, shared by both evaluators: one record per episode, the aggregate, ``eval.json`` and
``eval.md``.

    {"evaluator": "lockstep" | "services", "task", "objects", "checkpoint", "checkpoint_sha256", "policy_id",
     "seeds": [...],
     "settings": {...}, "episodes": [{"seed", "score", "success", "steps", "subtasks", "wall_s"}, ...],
     "episodes_n", "mean_score", "success_rate", "wall_s"}

Evaluation seeds start at ``DEFAULT_SEED_BASE``: the data generators run jobs 0..N-1 on base seed 0, so episode
seeds below it are the training scenes' and an evaluation there would score memorised layouts.
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path
from typing import Any

from training.eval.stats import wilson_interval

DEFAULT_SEED_BASE = 100_000
EVALUATORS = ("lockstep", "services")


def eval_seeds(episodes: int, seed_base: int = DEFAULT_SEED_BASE) -> list[int]:
    """``episodes`` consecutive seeds from ``seed_base``; ValueError naming the field for bad values."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes: must be a positive integer, got {episodes!r}")
    if isinstance(seed_base, bool) or not isinstance(seed_base, int) or seed_base < 0:
        raise ValueError(f"seed_base: must be a non-negative integer, got {seed_base!r}")
    return list(range(seed_base, seed_base + episodes))


def episode_record(seed: int, status: dict, steps: int, wall_s: float) -> dict[str, Any]:
    """One episode's result from the task status (``MujocoRobot.task_status`` / the episode request's reply); its
    ``diagnostics`` (the scene at the end: object to target, held) and ``done_step`` (the episode step each
    subtask latched at: how long the lid took, say) when the status has them."""
    out = {"seed": int(seed), "score": int(status["score"]), "success": bool(status["success"]), "steps": int(steps),
           "subtasks": {str(k): bool(v) for k, v in status["subtasks"].items()}, "wall_s": round(float(wall_s), 3)}
    if status.get("done_step"):
        out["done_step"] = {str(k): int(v) for k, v in status["done_step"].items()}
    if status.get("diagnostics"):
        out["diagnostics"] = {str(k): (bool(v) if isinstance(v, bool) else round(float(v), 4))
                              for k, v in status["diagnostics"].items()}
    return out


def done_at(record: dict) -> str:
    """The steps its subtasks latched at as one table cell (``name@step``), '-' when none did (or not recorded)."""
    return ", ".join(f"{k}@{v}" for k, v in (record.get("done_step") or {}).items()) or "-"


def end_state(record: dict) -> str:
    """The episode's diagnostics as one table cell (``key=value`` pairs), '-' for records without them."""
    d = record.get("diagnostics") or {}
    return ", ".join(f"{k}={'yes' if v is True else 'no' if v is False else v}" for k, v in d.items()) or "-"


def run_seeds(episode, seeds, progress=None, journal=None) -> list[dict]:
    """``episode(seed)`` for every seed in order; ``progress(k, n, record)`` after each (k counts from 1). With a
    ``training.eval.journal.EvalJournal`` a seed it holds is reused and every new episode is appended to it."""
    seeds, records = list(seeds), []
    if journal is not None and progress is not None and (journal.episodes or journal.other_key_lines
                                                         or journal.torn_lines):
        print(f"[eval] journal {journal.describe()}", file=sys.stderr, flush=True)
    for seed in seeds:
        record = journal.get(seed) if journal is not None else None
        if record is None:
            record = episode(seed)
            if journal is not None:
                journal.add(record)
        records.append(record)
        if progress is not None:
            progress(len(records), len(seeds), records[-1])
    return records


def check_workers(workers: int) -> None:
    """Both evaluators' ``workers`` (processes or stacks at once): an integer >= 1, else ValueError naming it."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: must be an integer >= 1, got {workers!r}")


def run_seeds_out_of_order(seeds, progress, journal, run_missing) -> list[dict]:
    """``run_seeds`` for executors that finish seeds in any order (worker processes, parallel stacks): the seeds
    ``journal`` holds are reused; ``run_missing(todo, on_record)`` runs the others and calls ``on_record(record)`` as
    each finishes (from any thread), which journals and reports it at once. Returns every record in seed order."""
    seeds = list(seeds)
    have = {s: journal.get(s) for s in seeds} if journal is not None else {}
    todo = [s for s in dict.fromkeys(seeds) if have.get(s) is None]
    reused, done, lock = len(seeds) - sum(1 for s in seeds if have.get(s) is None), {}, threading.Lock()
    if journal is not None and progress is not None and reused:
        print(f"[eval] journal {journal.describe()}", file=sys.stderr, flush=True)

    def on_record(record: dict) -> None:
        with lock:
            done[record["seed"]] = record
            if journal is not None:
                journal.add(record)
            if progress is not None:
                progress(reused + len(done), len(seeds), record)

    run_missing(todo, on_record)
    return [have.get(s) or done[s] for s in seeds]


def print_progress(k: int, n: int, record: dict) -> None:
    """One stderr line per finished episode (the command line's progress)."""
    print(f"[eval] {k}/{n} seed {record['seed']}: score {record['score']}, success {record['success']}, "
          f"{record['steps']} steps, {record['wall_s']:.1f} s", file=sys.stderr, flush=True)


def summary(evaluator: str, episodes: list[dict], *, task: str, objects: str, checkpoint: str | None,
            policy_id: str, settings: dict, wall_s: float, checkpoint_sha256: str | None = None) -> dict[str, Any]:
    """The report of a run (the JSON shape of the module docstring)."""
    if evaluator not in EVALUATORS:
        raise ValueError(f"evaluator: unknown {evaluator!r}; valid: {', '.join(EVALUATORS)}")
    n = len(episodes)
    return {"evaluator": evaluator, "task": task, "objects": objects, "checkpoint": checkpoint,
            "checkpoint_sha256": checkpoint_sha256, "policy_id": policy_id, "seeds": [e["seed"] for e in episodes], "settings": settings,
            "episodes": episodes, "episodes_n": n,
            "mean_score": round(sum(e["score"] for e in episodes) / n, 4) if n else 0.0,
            "success_rate": round(sum(e["success"] for e in episodes) / n, 4) if n else 0.0,
            "wall_s": round(float(wall_s), 3)}


def markdown(report: dict) -> str:
    """``eval.md``: what ran, then one row per episode, then the aggregate."""
    r = report
    lines = [f"# Evaluation: {r['task']} ({r['objects']} objects)", "",
             f"- evaluator: {r['evaluator']}", f"- policy: {r['policy_id']}",
             f"- checkpoint: {r['checkpoint'] or '-'}",
             "- settings: " + ", ".join(f"{k}={v}" for k, v in r["settings"].items()),
             f"- wall time: {r['wall_s']:.1f} s", "",
             "| seed | score | success | steps | wall s | done at step | end state |",
             "|---:|---:|:---:|---:|---:|---|---|"]
    lines += [f"| {e['seed']} | {e['score']} | {'yes' if e['success'] else 'no'} | {e['steps']} | {e['wall_s']:.1f} "
              f"| {done_at(e)} | {end_state(e)} |" for e in r["episodes"]]
    wins = sum(1 for e in r["episodes"] if e["success"])
    lo, hi = wilson_interval(wins, len(r["episodes"]))
    lines += ["", f"**mean score {r['mean_score']:.2f} / 10, success rate {r['success_rate']:.0%}** "
                  f"over {r['episodes_n']} episodes (95 % CI {lo:.0%}-{hi:.0%}, Wilson)", ""]
    return "\n".join(lines)


def write_report(report: dict, out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``eval.json`` and ``eval.md`` into ``out_dir`` (created); returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / "eval.json", out / "eval.md"
    js.write_text(json.dumps(report, indent=2) + "\n")
    md.write_text(markdown(report))
    return js, md
