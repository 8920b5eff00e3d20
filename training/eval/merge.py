"""``python -m training.eval.merge DIR [DIR ...] --out DIR``: one report from evaluations of the same policy run in
pieces (seed ranges in parallel processes, or a run widened later): the same evaluator, task, object set, policy and
settings, the checkpoint identical by content. Writes ``eval.json`` / ``eval.md`` and the journal of every episode
into ``--out``, so ``training.eval`` (or the pipeline's eval step) with that folder reuses them.

A report written before reports carried ``checkpoint_sha256`` is identified by hashing the file at its
``checkpoint`` path (which must still exist); ``--checkpoint`` names the file instead (a moved run folder).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from training.eval.journal import EvalJournal, checkpoint_sha256, eval_key
from training.eval.report import summary, write_report

_SAME = ("evaluator", "task", "objects", "policy_id", "settings")


def load_report(path: str | Path) -> dict:
    """An ``eval.json`` (or the folder holding one); ValueError naming the file for anything malformed."""
    p = Path(path)
    p = p / "eval.json" if p.is_dir() else p
    try:
        report = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{p}: not a readable eval report ({e})") from None
    missing = [k for k in (*_SAME, "checkpoint", "episodes") if k not in report]
    if missing:
        raise ValueError(f"{p}: not an eval report, missing {missing}")
    report["_path"] = str(p)
    return report


def merge_reports(reports: list[dict], checkpoint: str | Path | None = None) -> dict:
    """One report of all episodes, in seed order; ValueError naming the field that differs between two reports."""
    if not reports:
        raise ValueError("reports: need at least one")
    for r in reports:
        sha = r.get("checkpoint_sha256") or checkpoint_sha256(checkpoint or r["checkpoint"])
        if sha is None and r["checkpoint"] is not None:
            raise ValueError(f"{r['_path']}: checkpoint {r['checkpoint']} not found to identify it (--checkpoint)")
        r["checkpoint_sha256"] = sha
    first = reports[0]
    for r in reports[1:]:
        for k in (*_SAME, "checkpoint_sha256"):
            if json.dumps(r[k], sort_keys=True) != json.dumps(first[k], sort_keys=True):
                raise ValueError(f"{k}: {r['_path']} has {r[k]!r}, {first['_path']} has {first[k]!r}")
    by_seed: dict[int, dict] = {}
    for r in reports:
        for ep in r["episodes"]:
            old = by_seed.setdefault(ep["seed"], ep)
            if {k: v for k, v in old.items() if k != "wall_s"} != {k: v for k, v in ep.items() if k != "wall_s"}:
                raise ValueError(f"seed {ep['seed']}: two different results ({old['score']} and {ep['score']})")
    episodes = [by_seed[s] for s in sorted(by_seed)]
    return summary(first["evaluator"], episodes, task=first["task"], objects=first["objects"],
                   checkpoint=str(checkpoint) if checkpoint else first["checkpoint"], policy_id=first["policy_id"],
                   settings=first["settings"], wall_s=sum(float(r.get("wall_s", 0.0)) for r in reports),
                   checkpoint_sha256=first["checkpoint_sha256"])


def write_merged(report: dict, out: str | Path) -> tuple[Path, Path]:
    """The report and a journal holding its episodes (episodes already journalled there are not duplicated)."""
    key = eval_key(report["evaluator"], report["task"], report["objects"], report["checkpoint_sha256"],
                   report["policy_id"], report["settings"])
    journal = EvalJournal(out, key)
    for ep in report["episodes"]:
        if journal.get(ep["seed"]) is None:
            journal.add(ep)
    return write_report(report, out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.eval.merge", description=__doc__.split("\n\n")[0])
    ap.add_argument("reports", nargs="+", type=Path, help="eval.json files or the folders holding them")
    ap.add_argument("--out", type=Path, required=True, help="folder for the merged eval.json / eval.md / journal")
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="the evaluated checkpoint, when a report's path no longer points at it")
    a = ap.parse_args(argv)
    try:
        merged = merge_reports([load_report(p) for p in a.reports], a.checkpoint)
    except ValueError as e:
        ap.error(str(e))
    js, md = write_merged(merged, a.out)
    print(json.dumps({k: merged[k] for k in ("evaluator", "task", "objects", "checkpoint", "episodes_n",
                                             "mean_score", "success_rate")} | {"eval_json": str(js)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
