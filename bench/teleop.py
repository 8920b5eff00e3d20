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

Through Zenoh (``--zenoh-s`` seconds, 0 to skip): a router process (``python -m shared.bus``), an operator session
publishing the samples as ``OperatorInput`` at 90 Hz, a teleop session that on each one decodes it, runs the
packet validation, ``side_inputs`` and ``Retargeter.step`` and publishes the ``JointCommand``, and the operator
session receiving it: input -> JointCommand latency p50 / p99, against the same path with the teleop session only
echoing a JointCommand (the transport floor, interleaved in the same run). The service's loop adds its 30 Hz tick
on top (on average half a period, 16.7 ms: it runs on the robot's grid, not per input).
Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import threading
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, whatever the installed packages

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from _common import start_router  # noqa: E402
from services.teleop.packet import packet_from_message  # noqa: E402
from services.teleop.poses import SideInput, side_inputs  # noqa: E402
from services.teleop.retarget import Retargeter  # noqa: E402
from shared import action_layout as al  # noqa: E402
from shared.bus import BusSettings, Publisher, Subscriber, open_session  # noqa: E402
from shared.keys import Keys  # noqa: E402
from shared.messages import HandInput, JointCommand, OperatorInput  # noqa: E402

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


def message(sample: dict[str, SideInput], seq: int) -> OperatorInput:
    hands = {side: HandInput(pos=v.position, quat_wxyz=np.asarray(pin.Quaternion(v.rotation).coeffs())[[3, 0, 1, 2]],
                             fingers=np.asarray(v.fingers, np.float32)) for side, v in sample.items()}
    return OperatorInput.create(seq=seq, operator_id="bench", **hands)


def zenoh_latency(samples: list[dict[str, SideInput]], q0: np.ndarray, seconds: float) -> dict[str, list[float]]:
    """Input -> JointCommand through a router, the pipeline and the bare echo interleaved (even / odd seqs)."""
    keys, router, endpoint = Keys(), *start_router()
    settings = BusSettings(mode="client", connect=[endpoint], multicast=False)
    r = Retargeter(pivots={s: RHO for s in al.SIDES})
    r.start(q0, samples[0])
    sent: dict[int, int] = {}
    got: dict[str, list[float]] = {"pipeline": [], "echo": []}
    lock = threading.Lock()
    try:
        with open_session(settings) as op, open_session(settings) as tele:
            cmd_pub = Publisher(tele, keys.robot_teleop_cmd("bench"), JointCommand, express=True)
            zero = np.zeros(al.ACTION_DIM)

            def on_input(msg: OperatorInput, _key: str) -> None:
                if msg.header.seq % 2:  # the floor: the same messages, no work
                    q = zero
                else:
                    p = packet_from_message(msg, time.monotonic_ns())
                    q = r.step(p.side_inputs()).action
                cmd_pub.put(JointCommand.create(seq=msg.header.seq, robot_id="bench", q_target=q))

            def on_cmd(msg: JointCommand, _key: str) -> None:
                now = time.perf_counter_ns()
                with lock:
                    t0 = sent.pop(msg.header.seq, None)
                if t0 is not None:
                    got["echo" if msg.header.seq % 2 else "pipeline"].append((now - t0) * 1e-9)

            subs = [Subscriber(tele, keys.teleop_input("bench"), OperatorInput, on_input),
                    Subscriber(op, keys.robot_teleop_cmd("bench"), JointCommand, on_cmd)]
            in_pub = Publisher(op, keys.teleop_input("bench"), OperatorInput, express=True)
            time.sleep(0.5)  # declarations reach the router
            n = int(seconds * HZ)
            t_next = time.perf_counter()
            for i in range(n):
                sample = samples[1 + (i // 2) % (len(samples) - 1)]  # each sample twice: pipeline, then echo
                msg = message(sample, i)
                with lock:
                    sent[i] = time.perf_counter_ns()
                in_pub.put(msg)
                t_next += 1.0 / HZ
                time.sleep(max(0.0, t_next - time.perf_counter()))
            time.sleep(0.3)
            for x in (*subs, in_pub, cmd_pub):
                x.close()
    finally:
        router.terminate()
        router.wait(5)
    return got


def pct_us(xs, q) -> float:
    return float(np.percentile(np.asarray(xs) * 1e6, q))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=9000, help="operator samples (90 Hz)")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reach", type=float, default=0.05, help="wrist figure-eight amplitude [m]")
    ap.add_argument("--turn", type=float, default=0.3, help="wrist turn amplitude [rad]")
    ap.add_argument("--zenoh-s", type=float, default=15.0, help="seconds of 90 Hz input through Zenoh (0: skip)")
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

    zen = zenoh_latency(samples, q0, args.zenoh_s) if args.zenoh_s > 0 else None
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
    if zen is not None and zen["pipeline"] and zen["echo"]:
        fig.update({"zenoh_samples": len(zen["pipeline"]),
                    "zenoh_input_to_cmd_p50_us": pct_us(zen["pipeline"], 50),
                    "zenoh_input_to_cmd_p99_us": pct_us(zen["pipeline"], 99),
                    "zenoh_echo_p50_us": pct_us(zen["echo"], 50), "zenoh_echo_p99_us": pct_us(zen["echo"], 99)})
        fig["zenoh_ratio_p50"] = round(fig["zenoh_input_to_cmd_p50_us"] / fig["zenoh_echo_p50_us"], 2)
    print(f"retarget step  p50 {fig['step_p50_us']:.0f} us  p99 {fig['step_p99_us']:.0f} us  "
          f"max {fig['step_max_us']:.0f} us  (goal p99 <= {GOAL_P99_US:.0f} us: "
          f"{'met' if fig['goal_met'] else 'MISSED'})")
    print(f"dual-arm IK    p50 {fig['ik_p50_us']:.0f} us  p99 {fig['ik_p99_us']:.0f} us")
    print(f"side_inputs(OperatorInput) p50 {fig['side_inputs_p50_us']:.0f} us; IK outcomes {fig['ik_status']}")
    if "zenoh_samples" in fig:
        print(f"through Zenoh  input -> JointCommand p50 {fig['zenoh_input_to_cmd_p50_us']:.0f} us  p99 "
              f"{fig['zenoh_input_to_cmd_p99_us']:.0f} us; bare echo p50 {fig['zenoh_echo_p50_us']:.0f} us  p99 "
              f"{fig['zenoh_echo_p99_us']:.0f} us (ratio p50 {fig['zenoh_ratio_p50']}); "
              f"{fig['zenoh_samples']} samples")
    print(json.dumps({k: (round(v, 1) if k.endswith("_us") else v) for k, v in fig.items()}))


if __name__ == "__main__":
    main()
