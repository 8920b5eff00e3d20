"""Teleop retargeting library benchmark: per-step time of ``Retargeter.step`` on one dual-arm operator sample
(pivot correction + EMA/Slerp filter with limits + RelPose + dual-arm IK + hand retargeting), in-process.

    .venv/bin/python bench/teleop.py [--steps 9000] [--seed 0]

The operator is synthetic and seeded: both wrists trace figure-eights (+-5 cm, 0.25 Hz) while turning (+-0.3 rad
about a slowly changing axis), fingers open and close, with tracker noise (1 mm, 0.3 deg) at 90 Hz; the robot
starts over the table (``--reach`` / ``--turn`` scale the motion: larger motions reach the Piper's wrist limits,
and the IK outcome counts then show holds). Samples (``SideInput``) are built before the clock starts. Measured per step, in the same
run: the whole step, and the dual-arm IK alone (``DualArmIK.solve`` replayed on the step's own targets and
previous command), p50 / p99 in microseconds; plus the IK outcome counts and the cost of turning an
``OperatorInput`` message into samples (``side_inputs``). Goal (issue 9): p99 <= 3 ms in-process at 90 Hz.
Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, whatever the installed packages

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from services.teleop.poses import SideInput, side_inputs  # noqa: E402
from services.teleop.retarget import Retargeter  # noqa: E402
from shared import action_layout as al  # noqa: E402
from shared.messages import HandInput, OperatorInput  # noqa: E402

HZ = 90.0
GOAL_P99_US = 3000.0
Q_ARM = np.array([0.0, 1.2, -1.0, 0.0, 0.6, 0.0])
RHO = np.array([0.0, -0.02, 0.09])
CENTRE = {"left": np.array([0.4, 0.2, 1.0]), "right": np.array([0.4, -0.2, 1.0])}


def operator(steps: int, seed: int, reach: float = 0.05, turn: float = 0.3) -> list[dict[str, SideInput]]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(steps):
        t = i / HZ
        sample = {}
        for k, side in enumerate(al.SIDES):
            w = 2 * np.pi * 0.25
            c = CENTRE[side] + reach * np.array([np.sin(w * t + k), np.sin(2 * w * t) / 2, np.cos(w * t) / 2])
            axis = np.array([np.sin(0.1 * t), np.cos(0.13 * t), 0.5])
            rot = pin.exp3(turn * np.sin(w * t + k) * axis / np.linalg.norm(axis))
            rot = rot @ pin.exp3(rng.normal(0.0, np.deg2rad(0.3), 3))
            x_c = c - rot @ RHO + rng.normal(0.0, 1e-3, 3)
            fingers = np.clip(0.5 + 0.5 * np.sin(w * t + np.arange(6) * 0.3), 0.0, 1.0)
            sample[side] = SideInput(x_c, rot, fingers)
        out.append(sample)
    return out


def pct_us(xs, q) -> float:
    return float(np.percentile(np.asarray(xs) * 1e6, q))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=9000, help="operator samples (90 Hz)")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reach", type=float, default=0.05, help="wrist figure-eight amplitude [m]")
    ap.add_argument("--turn", type=float, default=0.3, help="wrist turn amplitude [rad]")
    args = ap.parse_args()

    samples = operator(args.steps + args.warmup, args.seed, args.reach, args.turn)
    q0 = al.REST.copy()
    q0[al.LEFT_ARM], q0[al.RIGHT_ARM] = Q_ARM, Q_ARM
    r = Retargeter(pivots={s: RHO for s in al.SIDES})
    r.start(q0, samples[0])
    step_s, ik_s, iters, status = [], [], [], Counter()
    for i, sample in enumerate(samples[1:]):
        q_prev = r.last_command
        t0 = time.perf_counter()
        out = r.step(sample)
        t1 = time.perf_counter()
        r.ik.solve(out.targets, q_prev)  # the IK alone, same targets and start
        t2 = time.perf_counter()
        if i >= args.warmup:
            step_s.append(t1 - t0)
            ik_s.append(t2 - t1)
            status.update(a.status for a in out.ik.arms.values())
            iters.extend(a.iterations for a in out.ik.arms.values())

    msg = OperatorInput.create(operator_id="bench", left=HandInput(pos=CENTRE["left"], quat_wxyz=[1.0, 0, 0, 0]),
                               right=HandInput(pos=CENTRE["right"], quat_wxyz=[1.0, 0, 0, 0]))
    conv = []
    for _ in range(2000):
        t0 = time.perf_counter()
        side_inputs(msg)
        conv.append(time.perf_counter() - t0)

    fig = {
        "steps": len(step_s), "reach_m": args.reach, "turn_rad": args.turn,
        "step_p50_us": pct_us(step_s, 50), "step_p99_us": pct_us(step_s, 99), "step_max_us": pct_us(step_s, 100),
        "ik_p50_us": pct_us(ik_s, 50), "ik_p99_us": pct_us(ik_s, 99),
        "side_inputs_p50_us": pct_us(conv, 50),
        "ik_status": dict(sorted(status.items())),
        "ik_iterations_p50": float(np.percentile(iters, 50)), "ik_iterations_p99": float(np.percentile(iters, 99)),
        "goal_step_p99_us": GOAL_P99_US,
        "goal_met": pct_us(step_s, 99) <= GOAL_P99_US,
        "budget_at_90hz_us": 1e6 / HZ,
        "cpu": platform.processor() or platform.machine(),
    }
    print(f"retarget step  p50 {fig['step_p50_us']:.0f} us  p99 {fig['step_p99_us']:.0f} us  "
          f"max {fig['step_max_us']:.0f} us  (goal p99 <= {GOAL_P99_US:.0f} us: "
          f"{'met' if fig['goal_met'] else 'MISSED'})")
    print(f"dual-arm IK    p50 {fig['ik_p50_us']:.0f} us  p99 {fig['ik_p99_us']:.0f} us")
    print(f"side_inputs(OperatorInput) p50 {fig['side_inputs_p50_us']:.0f} us; IK outcomes {fig['ik_status']}")
    print(json.dumps({k: (round(v, 1) if k.endswith("_us") else v) for k, v in fig.items()}))


if __name__ == "__main__":
    main()
