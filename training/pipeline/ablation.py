"""The co-training ablation, one call (the analogue of paper Table II): each row adds one ingredient to the one
above, with the same robot demonstrations (one R store), the same stage configs and the same evaluation seeds.

    row               stage 1 (HB)   stage 2 sources            DAgger   stage 3
    R                 -              R                          -        R
    R + DAgger        -              R                          yes      R + recoveries
    + G               -              G, R                       yes      R + recoveries
    + HT raw ego      -              HT (raw ego), G, R         yes      R + recoveries
    + HT aligned      -              HT (GeoFormer), G, R       yes      R + recoveries
    + HB (full)       yes            HT (GeoFormer), G, R       yes      R + recoveries
    R + HB stage 1    yes            R                          -        R

The last row is a side row, compared with R (its "row above"): broad ego pretraining and the robot demos only, the
paper's "Human-to-Robot learning only" row. Rows with the same stage-1 / stage-2 recipe share those runs (copied,
not retrained), and every row with stage 1 shares it (it depends on HB and the config only). Writes
``ablation.json`` and ``ablation.md`` (success, score, which evaluator, and the wall seconds each row took, shared
runs included); rows run by earlier calls into the same folder (same task and config) stay in the table, so the
rows can be run one at a time over several working periods.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

from training.eval.stats import paired, wilson_interval
from training.pipeline.config import PipelineConfig
from training.pipeline.run import run_pipeline

ROWS: dict[str, dict] = {
    "R": {"stage1": False, "stage2": ("R",), "dagger": False},
    "R + DAgger": {"stage1": False, "stage2": ("R",), "dagger": True},
    "+ G": {"stage1": False, "stage2": ("G", "R"), "dagger": True},
    "+ HT raw ego": {"stage1": False, "stage2": ("HT", "G", "R"), "dagger": True},
    "+ HT aligned": {"stage1": False, "stage2": ("HT_aligned", "G", "R"), "dagger": True},
    "+ HB (full)": {"stage1": True, "stage2": ("HT_aligned", "G", "R"), "dagger": True},
    "R + HB stage 1": {"stage1": True, "stage2": ("R",), "dagger": False, "adds_to": "R"},
}


def slug(row: str) -> str:
    """The row's folder name: lower case, every run of other characters one underscore ("R + DAgger" -> r_dagger)."""
    return re.sub(r"[^a-z0-9]+", "_", row.lower()).strip("_")


def _row_steps(spec: dict) -> list[str]:
    steps = (["stage1"] if spec["stage1"] else [])
    steps += ["geoformer", "align"] if "HT_aligned" in spec["stage2"] else []
    steps += ["stage2"]
    return steps + (["dagger"] if spec["dagger"] else []) + ["stage3", "eval"]


def _finished_stages(run: Path) -> set[str]:
    """The training stages a row's pipeline.json records as run to their last step."""
    try:
        steps = json.loads((run / "pipeline.json").read_text()).get("steps", {})
    except (OSError, json.JSONDecodeError, AttributeError):
        return set()
    return {name for name, s in steps.items() if isinstance(s, dict) and s.get("done") is True}


def _share(out: Path, row: str, run: Path, log: Callable[[str], None]) -> None:
    """Copy the finished stage-1 / stage-2 runs of another row of this folder with the same recipe (skipped by
    resume afterwards): stage 1 from any row that has one, stage 2 from a row with the same stage 1 and stage-2
    sources; an unfinished one is never copied (the row trains its own)."""
    spec = ROWS[row]
    for other, o in ROWS.items():
        if other == row:
            continue
        same = {"stage1": spec["stage1"] and o["stage1"],
                "stage2": (o["stage1"], tuple(o["stage2"])) == (spec["stage1"], tuple(spec["stage2"]))}
        src = out / slug(other)
        finished = _finished_stages(src)
        for stage in ("stage1", "stage2"):
            if same[stage] and stage in finished and (src / stage).is_dir() and not (run / stage).exists():
                shutil.copytree(src / stage, run / stage)
                log(f"ablation: {row}: {stage} copied from {other} (the same recipe)")


def run_ablation(cfg: PipelineConfig, task: str, data_root: str | Path, out: str | Path, *,
                 rows: Sequence[str] | None = None, geoformer: str | None = None, device: str = "auto",
                 progress: bool = True, eval_workers: int = 1, log: Callable[[str], None] = print) -> dict:
    rows = list(ROWS) if rows is None else list(rows)
    bad = [r for r in rows if r not in ROWS]
    if bad:
        raise ValueError(f"rows: unknown {bad}; valid: {list(ROWS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table: list[dict] = []
    report = {"task": task, "config": cfg.name, "rows": []}
    for row in rows:
        spec, run = ROWS[row], out / slug(row)
        run.mkdir(parents=True, exist_ok=True)
        _share(out, row, run, log)
        result = run_pipeline(cfg, task, data_root, run, steps=_row_steps(spec), stage2_sources=spec["stage2"],
                              geoformer=geoformer, device=device, progress=progress, eval_workers=eval_workers,
                              log=log)
        ev = result["steps"].get("eval", {})
        table.append({"row": row, "run": str(run), "done": result["done"],
                      "success_rate": ev.get("success_rate"), "mean_score": ev.get("mean_score"),
                      "episodes": ev.get("episodes_n"), "evaluator": ev.get("evaluator"),
                      "wall_s": round(sum(s.get("wall_s", 0.0) for s in result["steps"].values()), 1)})
        report = _write(out, task, cfg.name, table, cfg.train_seed)  # after every row: a kill loses no row
        if not result["done"]:  # stopped (SIGTERM, --max-minutes): the next rows would start from half a run
            log(f"ablation: {row}: stopped at {result.get('stopped_at')}; run the same command again to go on")
            break
        log(f"ablation: {row}: success {ev.get('success_rate')} score {ev.get('mean_score')}")
    return report


def _outcomes(row: dict) -> list[dict] | None:
    """The row's per-seed results from its run's ``eval/eval.json`` (seed, success, score), None if unreadable."""
    try:
        episodes = json.loads((Path(row["run"]) / "eval" / "eval.json").read_text())["episodes"]
        return [{"seed": int(e["seed"]), "success": bool(e["success"]), "score": int(e["score"])} for e in episodes]
    except (OSError, KeyError, TypeError, ValueError):
        return None


def _write(out: Path, task: str, config: str, table: list[dict], train_seed: int = 0) -> dict:
    """ablation.json (atomically) and ablation.md: this call's rows over those earlier calls left there."""
    rows = merge_rows(_earlier_rows(out / "ablation.json", task, config, train_seed), table)
    for r in rows:
        if r.get("done") and not r.get("outcomes"):
            r["outcomes"] = _outcomes(r)
    report = {"task": task, "config": config, "train_seed": train_seed, "rows": rows}
    tmp = out / "ablation.json.tmp"
    tmp.write_text(json.dumps(report, indent=2))
    os.replace(tmp, out / "ablation.json")
    (out / "ablation.md").write_text(markdown(report))
    return report


def _earlier_rows(path: Path, task: str, config: str, train_seed: int = 0) -> list[dict]:
    """The rows an earlier call of the same task, pipeline config and training seed wrote into this folder's
    ablation.json."""
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return []
    if (not isinstance(old, dict) or old.get("task") != task or old.get("config") != config
            or old.get("train_seed", 0) != train_seed):
        return []
    return [r for r in old.get("rows", []) if isinstance(r, dict) and r.get("row") in ROWS]


def merge_rows(earlier: list[dict], now: list[dict]) -> list[dict]:
    """Rows of this call replace the same rows of earlier calls, the others are kept; in the table's order."""
    rows = {r["row"]: r for r in earlier} | {r["row"]: r for r in now}
    return [rows[name] for name in ROWS if name in rows]


def _vs(a: dict | None, b: dict) -> str:
    """McNemar's exact p of row b against row a on their common seeds ("—" when either has no outcomes)."""
    if a is None or not a.get("outcomes") or not b.get("outcomes"):
        return "—"
    p = paired(a["outcomes"], b["outcomes"])
    return f"{p['mcnemar_p']:.2f} ({p['b_only']}/{p['a_only']})" if p["seeds_n"] else "—"


def markdown(report: dict) -> str:
    seed = f", training seed {report['train_seed']}" if report.get("train_seed") else ""
    lines = [f"# Co-training ablation — {report['task']} (pipeline config `{report['config']}`{seed})", "",
             "| row | success | 95 % CI | mean score (0-10) | episodes | p vs row above | p vs R | evaluator "
             "| compute (wall s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    rows = report["rows"]
    base = next((r for r in rows if r["row"] == "R"), None)
    by_name = {r["row"]: r for r in rows}
    for i, r in enumerate(rows):
        adds_to = ROWS[r["row"]].get("adds_to")
        above = by_name.get(adds_to) if adds_to else (rows[i - 1] if i else None)
        succ = "—" if r["success_rate"] is None else f"{100 * r['success_rate']:.0f} %"
        score = "—" if r["mean_score"] is None else f"{r['mean_score']:.2f}"
        ci = "—"
        if r["success_rate"] is not None and r.get("episodes"):
            lo, hi = wilson_interval(round(r["success_rate"] * r["episodes"]), r["episodes"])
            ci = f"{100 * lo:.0f}–{100 * hi:.0f} %"
        lines.append(f"| {r['row']} | {succ} | {ci} | {score} | {r['episodes'] or '—'} | "
                     f"{_vs(above, r)} | {_vs(base if r is not base else None, r)} | "
                     f"{r['evaluator'] or '—'} | {r['wall_s']:.0f} |")
    side = [f"{name} is a side row, tested against {ROWS[name]['adds_to']} (not the row above it)."
            for name in by_name if ROWS[name].get("adds_to")]
    lines += ["", *side] if side else []
    lines += ["", "Rows share their stage-1/stage-2 runs where the recipe is the same; compute counts them in each row.",
              "p: McNemar's exact test on the seeds both rows ran (the same scenes), with (seeds only this row "
              "solved / only the other did); 95 % CI: Wilson interval of the success rate."]
    return "\n".join(lines) + "\n"
