"""``python -m training.eval.difficulty REPORT [REPORT ...] [--out DIR]``: which scenes are hard. Evaluations of one
task share their seeds (``report.eval_seeds``), i.e. the same scenes, so pooling many policies' reports says how
often each seed is solved; this sets that beside where the seed put things (``Task.layout``: object and target
positions at the episode's start) and the correlation of every layout number with the per-seed success rate.

A seed no policy solves that sits in a corner of the layout space the demonstrations cover just as well points at
what the policies do not resolve (an object's position, say), not at missing data. Reports of one task and object
set only; the scripted expert's own reports are left out unless ``--include-expert``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from training.eval.merge import load_report
from training.eval.policies import EXPERT_POLICY_ID as EXPERT_ID


def _counted(report: dict, include_expert: bool) -> bool:
    return include_expert or report.get("policy_id") != EXPERT_ID


def pooled_outcomes(reports: list[dict], *, include_expert: bool = False) -> dict[int, dict]:
    """Per seed over every report: ``runs``, ``solved``, ``rate`` and the ``scores``. The reports must share task
    and object set (ValueError naming both otherwise)."""
    keys = {(r.get("task"), r.get("objects")) for r in reports}
    if len(keys) != 1:
        raise ValueError(f"reports: one task and object set expected, got {sorted(map(str, keys))}")
    per: dict[int, dict] = defaultdict(lambda: {"runs": 0, "solved": 0, "scores": []})
    for r in reports:
        if not _counted(r, include_expert):
            continue
        for e in r.get("episodes", []):
            s = per[int(e["seed"])]
            s["runs"] += 1
            s["solved"] += bool(e["success"])
            s["scores"].append(e["score"])
    return {seed: {**v, "rate": v["solved"] / v["runs"]} for seed, v in sorted(per.items())}


def seed_layouts(task: str, seeds, objects: str = "seen") -> dict[int, dict[str, float]]:
    """``Task.layout`` at the start of each seed's episode, on a robot without cameras (the scene as
    ``MujocoRobot.reset`` leaves it for the policy)."""
    from services.robot_sim.config import SimConfig
    from services.robot_sim.mujoco_robot import MujocoRobot

    robot = MujocoRobot(SimConfig(task=task, objects=objects, render=False))
    out = {}
    for seed in seeds:
        robot.reset(seed=int(seed))
        out[int(seed)] = robot.task.layout(robot.model, robot.data)
    return out


def layout_correlation(layouts: dict[int, dict[str, float]], outcomes: dict[int, dict]) -> dict[str, float]:
    """Pearson's r between each layout number and the per-seed success rate over the seeds both have (NaN where
    either is constant)."""
    seeds = sorted(set(layouts) & set(outcomes))
    if len(seeds) < 3:
        raise ValueError(f"layout_correlation: needs >= 3 seeds with both a layout and outcomes, got {len(seeds)}")
    rate = np.array([outcomes[s]["rate"] for s in seeds])
    out = {}
    for name in layouts[seeds[0]]:
        x = np.array([layouts[s][name] for s in seeds])
        out[name] = float("nan") if x.std() == 0 or rate.std() == 0 else round(float(np.corrcoef(x, rate)[0, 1]), 3)
    return out


def to_markdown(outcomes: dict[int, dict], layouts: dict[int, dict[str, float]], corr: dict[str, float],
                n_reports: int) -> str:
    names = list(corr)
    lines = [f"Per-seed success over {n_reports} evaluation reports, hardest first.", "",
             "| seed | solved / runs | scores | " + " | ".join(names) + " |",
             "|---|---|---|" + "---|" * len(names)]
    for seed in sorted(outcomes, key=lambda s: (outcomes[s]["rate"], s)):
        o = outcomes[seed]
        hist = defaultdict(int)
        for sc in o["scores"]:
            hist[sc] += 1
        scores = " ".join(f"{k}×{hist[k]}" for k in sorted(hist))
        lay = layouts.get(seed, {})
        lines.append(f"| {seed} | {o['solved']} / {o['runs']} | {scores} | "
                     + " | ".join(f"{lay.get(n, float('nan')):.3f}" for n in names) + " |")
    lines += ["", "| r (layout, success rate) | " + " | ".join(names) + " |", "|---|" + "---|" * len(names),
              "| | " + " | ".join(f"{corr[n]:+.2f}" for n in names) + " |"]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.eval.difficulty", description=__doc__.split("\n\n")[0])
    p.add_argument("reports", nargs="+", help="eval.json files or the folders holding them")
    p.add_argument("--include-expert", action="store_true", help="count the scripted expert's reports too")
    p.add_argument("--out", default=None, help="write difficulty.md / difficulty.json here")
    a = p.parse_args(argv)
    try:
        reports = [load_report(r) for r in a.reports]
        outcomes = pooled_outcomes(reports, include_expert=a.include_expert)
        if not outcomes:
            raise ValueError("reports: no episodes to pool")
        task, objects = reports[0]["task"], reports[0]["objects"]
        layouts = seed_layouts(task, outcomes, objects)
        corr = layout_correlation(layouts, outcomes)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    used = sum(_counted(r, a.include_expert) for r in reports)
    md = to_markdown(outcomes, layouts, corr, used)
    print(md, end="")
    result = {"task": task, "objects": objects, "reports": used,
              "seeds": {str(s): {**outcomes[s], "layout": layouts[s]} for s in outcomes}, "correlation": corr}
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "difficulty.md").write_text(md)
        (out / "difficulty.json").write_text(json.dumps(result, indent=1))
    print(json.dumps({"seeds": len(outcomes), "reports": used, "correlation": corr}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
