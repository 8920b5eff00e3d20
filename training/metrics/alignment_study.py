"""The action-alignment study (docs/action_alignment_study.md): IoU_PCA (paper eq. (24)) and OVL (eq. (25)) of
freshly made HT and G actions against the expert's (R). Per job, the person's recording is made twice, with the
style's hand deviations everywhere (``still_deviation`` 1, the style before the study) and with the default style
(smaller where the hand is still), and the first is converted twice: exact IK and the IK that prefers the rest
posture near singular configurations (``DEMO_POSTURE``). Rows: "before" (full deviations, exact IK), the
conversion fix alone, and "after" (default style, posture IK, what the generator now makes).

    python -m training.metrics.alignment_study --task open_box --jobs 20 --out /tmp/study [--docs docs]

Per job index k the seeds are the generator's (``job_seed``): R is the expert's command sequence for its scene
(``expert_plan``, the commands an R job records); HT/G is ``make_task_recording`` without rendering (the actions
do not depend on the images), the generator's defects and curation, then ``retarget_timeline``. A control row
converts the R plans themselves (no style, no tracker noise): what the conversion alone costs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from services.robot_sim.avatar import HumanScene
from services.robot_sim.tasks import make_task
from services.robot_sim.tasks.variation import OperatorVariation
from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.ik import DEMO_POSTURE
from shared import action_layout as al
from training.data.curation_filters import nearest
from training.data.generate import convert
from training.data.generate.human import Rig, record
from training.data.generate.ht import expert_plan, make_task_recording, tracker_for
from training.data.generate.sources import inject_defects, job_seed
from training.data.generate.style import HumanStyle, StyleDraw, styled
from training.metrics.compare import SAMPLES, action_alignment
from training.metrics.plots import plot_kdes, plot_pca_support
from training.metrics.stores import sample_frames

EXACT = {"posture_weight": 0.0}
IK_VARIANTS = {"exact": EXACT, "posture": DEMO_POSTURE}
FULL_DEVIATION = HumanStyle(still_deviation=1.0)  # the style before the study: deviations as large at rest
FIGURES = {"full deviation, exact IK": "before", "full deviation, posture IK": "posture",
           "default style, posture IK": "after"}
CLEAN = HumanStyle(speed=(1.0, 1.0), pace_wobble=0.0, hesitations_per_10s=0.0, lead_in_s=(0.0, 0.0), offset_m=0.0,
                   offset_rad=0.0, finger_gain=(1.0, 1.0))


def converted(rec, posture: dict, segments) -> list[np.ndarray]:
    """The actions of each curated segment of ``rec`` through the library with the IK ``posture`` fields."""
    tl, actions = convert.retarget_timeline(rec, retargeter=convert.retargeter_for(rec, posture=posture))
    return [actions[nearest(tl, np.asarray(seg.t))[0]] for seg in segments]


def human_job(source: str, task: str, index: int, variation: OperatorVariation | None = None
              ) -> dict[str, list[np.ndarray]]:
    """One HT/G job as the generator makes it (without images): {variant: actions of each curated segment}."""
    seed = job_seed(source, index)
    out = {}
    for style_name, style, iks in (("full deviation", FULL_DEVIATION, IK_VARIANTS),
                                   ("default style", HumanStyle(), {"posture": DEMO_POSTURE})):
        rec = make_task_recording(source, task, seed, style=style, render=False, variation=variation)
        if inject_defects is not None:
            rec = inject_defects(rec, np.random.default_rng([seed, 97]))
        segments, _ = convert.segments_of(rec)
        out.update({f"{style_name}, {ik} IK": converted(rec, p, segments) for ik, p in iks.items()})
    return out


def clean_replay(task: str, actions: np.ndarray, seed: int) -> dict[str, list[np.ndarray]]:
    """The expert's own plan performed by a clean human (no style, no noise, no dropouts), converted."""
    traj = ExpertTrajectory.from_actions(actions)
    tracker = dataclasses.replace(tracker_for("G", seed), position_noise_m=0.0, rotation_noise_rad=0.0,
                                  finger_noise=0.0, loss_rate_hz=0.0, drop_prob=0.0)
    with HumanScene(make_task(task), seed=0, renderer=False) as scene:
        rec = record(scene, styled(traj, StyleDraw.sample(CLEAN, traj.duration, seed), CLEAN), Rig("robot", tracker),
                     source="G", instruction="", seed=seed, render=False, meta={"task": task})
    segments = [convert.whole_segment(rec)]
    return {f"no style, {name} IK": converted(rec, posture, segments) for name, posture in IK_VARIANTS.items()}


def spread_table(sets: dict[str, np.ndarray]) -> list[dict]:
    """Per action coordinate: mean and standard deviation in each set."""
    return [{"name": n, **{k: [round(float(a[:, i].mean()), 3), round(float(a[:, i].std()), 3)]
                           for k, a in sets.items()}} for i, n in enumerate(al.NAMES)]


def measure(human: np.ndarray, robot: np.ndarray, rng: np.random.Generator, samples: int = SAMPLES):
    a, b = sample_frames([human], samples, rng), sample_frames([robot], samples, rng)
    return action_alignment(a, b), len(a), len(b)


def run(task: str, jobs: int, out: Path, docs: Path | None = None, seed: int = 0,
        variation: OperatorVariation | None = None) -> dict:
    """``variation``: the expert's operator-like variation for R's plans and the plans the avatar performs (the
    generator's default, ``OperatorVariation()``), or None (the plan as written, what the study first measured)."""
    out.mkdir(parents=True, exist_ok=True)
    plans = [expert_plan(task, job_seed("R", k), variation=variation) for k in range(jobs)]
    robot = np.concatenate([p[0] for p in plans])
    rows, sets = [], {"R": robot}
    pooled: dict[tuple[str, str], list] = {}
    for source in ("HT", "G"):
        for k in range(jobs):
            for ik, segs in human_job(source, task, k, variation).items():
                pooled.setdefault((source, ik), []).extend(segs)
            print(f"{source} job {k + 1}/{jobs}", flush=True)
    for k, (actions, info) in enumerate(plans):
        for ik, segs in clean_replay(task, actions, info["scene_seed"]).items():
            pooled.setdefault(("R replayed clean", ik), []).extend(segs)
    for (source, ik), segs in pooled.items():
        human = np.concatenate(segs)
        res, n_a, n_b = measure(human, robot, np.random.default_rng(seed))
        sets[f"{source} {ik}"] = human
        rows.append({"source": source, "ik": ik, "frames": int(len(human)), "samples": [n_a, n_b],
                     "iou_pca": round(res.support.iou, 4), "mean_ovl": round(res.mean_ovl, 4),
                     "ovl": {g: round(v.ovl, 4) for g, v in res.groups.items()},
                     "cells": [int(res.support.cells_a.sum()), int(res.support.cells_b.sum())]})
        print(f"{source:<17} {ik:<28} IoU_PCA {res.support.iou:.3f}  mean OVL {res.mean_ovl:.3f}  "
              + " ".join(f"{g} {v.ovl:.3f}" for g, v in res.groups.items()), flush=True)
        if docs is not None and source == "HT" and ik in FIGURES:
            docs.mkdir(parents=True, exist_ok=True)
            labels = (f"HT ({ik})", "R")
            plot_pca_support(res.support, docs / f"action_alignment_pca_{FIGURES[ik]}.png", labels)
            plot_kdes(res.groups, docs / f"action_alignment_kde_{FIGURES[ik]}.png", labels)
    rng = np.random.default_rng(seed)
    halves = rng.permutation(jobs)
    r_a = np.concatenate([plans[k][0] for k in halves[: jobs // 2]])
    r_b = np.concatenate([plans[k][0] for k in halves[jobs // 2:]])
    ceil = action_alignment(r_a, r_b)
    result = {"task": task, "jobs": jobs, "robot_frames": int(len(robot)), "rows": rows,
              "variation": None if variation is None else dataclasses.asdict(variation),
              "r_vs_r_halves": {"iou_pca": round(ceil.support.iou, 4), "mean_ovl": round(ceil.mean_ovl, 4),
                                "frames": [int(len(r_a)), int(len(r_b))]},
              "spread": spread_table(sets)}
    print(f"R half vs R half ({len(r_a)} / {len(r_b)} frames): IoU_PCA {ceil.support.iou:.3f}  "
          f"mean OVL {ceil.mean_ovl:.3f}")
    (out / "study.json").write_text(json.dumps(result, indent=1))
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.metrics.alignment_study", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="open_box", choices=("open_box", "pick_place"))
    p.add_argument("--jobs", type=int, default=20, help="job indices per source (default %(default)s)")
    p.add_argument("--out", required=True, help="folder for study.json")
    p.add_argument("--docs", help="folder for the HT-vs-R PNGs (action_alignment_{pca,kde}_{before,posture,after}.png)")
    p.add_argument("--seed", type=int, default=0, help="frame-sampling seed")
    p.add_argument("--variation", default="operator", choices=("operator", "none"),
                   help="the expert's operator-like variation for every plan (operator: the generator's default; "
                        "none: each plan as written)")
    args = p.parse_args(argv)
    if args.jobs < 2:
        print("error: --jobs: need at least 2", file=sys.stderr)
        return 2
    run(args.task, args.jobs, Path(args.out), Path(args.docs) if args.docs else None, args.seed,
        OperatorVariation() if args.variation == "operator" else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
