"""Control-loop benchmark of the robot runtime on the MuJoCo backend (three cameras, 240x320).

    .venv/bin/python bench/control_loop.py [--seconds 6] [--camera-hz 30,15,0] [--realtime-priority 10]

Measures, in the same run:
  1. physics only: one ``send_joint_target`` (control_dt / physics_dt MuJoCo substeps) per tick, back to back;
  2. physics + render: the same plus ``read_cameras()`` (three cameras) in the tick, back to back;
  3. the real runtime loop at 30 Hz (deadline scheduler) with the frame grabber on its own thread at each
     camera rate, observations JPEG-encoded and published on a zenoh session by the bus sink thread, and a
     synthetic policy thread streaming 50-step chunks every 6 ticks: achieved control rate, tick-start jitter
     (lateness behind the deadline) p50/p99, tick work time, achieved camera rate, real-time factor -- with the
     control thread under the normal scheduler and under SCHED_FIFO (the service default), side by side;
  0. baseline: a bare deadline loop doing nothing, normal vs SCHED_FIFO: the wake-up jitter this machine gives.
Targets: 30.0 Hz +- 0.3 and p99 jitter <= 3 ms. The last line is one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, whatever the installed packages
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

from robot_runtime import DeadlineScheduler, FrameGrabber, RobotRuntime, RuntimeConfig  # noqa: E402
from robot_runtime.node import BusSink  # noqa: E402
from services.robot_sim.config import SimConfig  # noqa: E402
from services.robot_sim.mujoco_robot import MujocoRobot  # noqa: E402
from shared import action_layout as al  # noqa: E402
from shared.bus import BusSettings, open_session  # noqa: E402
from shared.keys import Keys  # noqa: E402
from shared.messages import ActionChunk  # noqa: E402

CAMS = ("top", "wrist_left", "wrist_right")


def per_tick_ms(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e3


def sequential(robot: MujocoRobot) -> dict:
    q = al.REST.copy()
    phys = per_tick_ms(lambda: robot.send_joint_target(q), 150)
    both = per_tick_ms(lambda: (robot.send_joint_target(q), robot.read_cameras()), 30)
    render = per_tick_ms(robot.read_cameras, 30)
    return {"physics_ms_per_tick": phys, "physics_render_ms_per_tick": both, "render3_ms": render}


def policy_feeder(rt: RobotRuntime, sink, stop: threading.Event, every_ticks: int = 6) -> None:
    """A stand-in policy: every few ticks a 50-step chunk from the newest observation (small sinusoid)."""
    seq = 0
    while not stop.wait(every_ticks * al.CONTROL_DT):
        obs = sink.last_obs
        if obs is None:
            continue
        seq += 1
        t = obs.header.seq + 1 + np.arange(al.HORIZON)
        acts = al.REST[None, :] + 0.2 * np.sin(2 * np.pi * 0.3 * t * al.CONTROL_DT)[:, None] * np.ones(al.ACTION_DIM)
        acts = np.clip(acts, al.LOWER, al.UPPER).astype(np.float32)
        rt.submit_chunk(ActionChunk.create(seq=seq, source="bench-policy", robot_id=rt.cfg.robot_id,
                                           obs_seq=obs.header.seq, obs_stamp_ns=obs.header.stamp_ns, actions=acts))


class TapSink(BusSink):
    last_obs = None

    def observation(self, msg):
        self.last_obs = msg
        super().observation(msg)


def bare_loop(priority: int, seconds: float) -> dict:
    sched = DeadlineScheduler(al.CONTROL_DT, lambda: None, realtime_priority=priority)
    th = threading.Thread(target=sched.run, kwargs={"max_ticks": int(seconds * al.CONTROL_HZ)})
    th.start()
    th.join()
    return {**sched.stats.summary(), "realtime": sched.realtime}


def loop(robot: MujocoRobot, session, camera_hz: float, seconds: float, priority: int) -> dict:
    cfg = RuntimeConfig(robot_id="bench", hold_after_s=0.5, stop_after_s=2.0)
    sink = TapSink(session, Keys("ew2dbench"), "bench")
    grabber = FrameGrabber(robot, camera_hz) if camera_hz > 0 else None
    rt = RobotRuntime(robot, cfg, sink, frames=(lambda: grabber.latest()[0]) if grabber else None)
    stop = threading.Event()
    feeder = threading.Thread(target=policy_feeder, args=(rt, sink, stop), daemon=True)
    sched = DeadlineScheduler(cfg.control_dt, rt.safe_tick, stop, realtime_priority=priority)
    timer = threading.Timer(seconds, stop.set)
    if grabber:
        grabber.start()
        while not grabber.latest()[0]:
            time.sleep(0.01)
    sim0, wall0 = robot.physics_time, time.perf_counter()
    feeder.start()
    timer.start()
    control = threading.Thread(target=sched.run, name="control-loop")  # its own thread: the priority stays there
    control.start()
    control.join()
    stats = sched.stats
    wall, sim = time.perf_counter() - wall0, robot.physics_time - sim0
    feeder.join()
    if grabber:
        grabber.close()
    sink.close()
    s = stats.summary()
    cam = grabber.stats.summary() if grabber else {}
    return {**s, "camera_hz_target": camera_hz, "camera_rate_hz": cam.get("rate_hz", 0.0),
            "render_p50_ms": cam.get("work_p50_ms", 0.0), "rtf": sim / wall, "tick_errors": rt.counters["tick_errors"],
            "chunks_accepted": rt.counters["chunks_accepted"], "mode": rt.mode,
            "obs_dropped_by_sink": sink.dropped_obs, "realtime": sched.realtime}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="duration of each loop run")
    ap.add_argument("--camera-hz", default="30,15,0", help="camera rates to run the loop with (0: state only)")
    ap.add_argument("--realtime-priority", type=int, default=10, help="SCHED_FIFO priority of the control thread")
    ap.add_argument("--image-height", type=int, default=240)
    ap.add_argument("--image-width", type=int, default=320)
    args = ap.parse_args()
    sys.setswitchinterval(0.0005)  # as the service does (gil_switch_interval_s)
    prio = args.realtime_priority
    robot = MujocoRobot(SimConfig(robot_id="bench", image_hw=(args.image_height, args.image_width), cameras=CAMS))
    out: dict = {"cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
                 "image_hw": [args.image_height, args.image_width], "cameras": len(CAMS)}
    for p in (0, prio):
        b = bare_loop(p, 3.0)
        tag = "bare_rt" if b["realtime"] else "bare"
        print(f"baseline bare loop ({'SCHED_FIFO' if b['realtime'] else 'normal scheduler'}): "
              f"{b['rate_hz']:.2f} Hz, jitter p50 {b['jitter_p50_ms']:.2f} ms p99 {b['jitter_p99_ms']:.2f} ms", flush=True)
        out.update({f"{tag}_jitter_p50_ms": b["jitter_p50_ms"], f"{tag}_jitter_p99_ms": b["jitter_p99_ms"]})
    with robot, open_session(BusSettings(mode="peer", connect=[], listen=[], multicast=False)) as session:
        seq = sequential(robot)
        out.update(seq)
        print(f"sequential: physics {seq['physics_ms_per_tick']:.2f} ms/tick, physics+render "
              f"{seq['physics_render_ms_per_tick']:.2f} ms/tick (render of 3 cameras {seq['render3_ms']:.2f} ms), "
              f"tick budget {al.CONTROL_DT * 1e3:.1f} ms", flush=True)
        hzs = [float(h) for h in args.camera_hz.split(",") if h.strip()]
        runs = [(hzs[0], 0)] + [(hz, prio) for hz in hzs] if prio > 0 else [(hz, 0) for hz in hzs]
        for hz, p in runs:
            r = loop(robot, session, hz, args.seconds, p)
            tag = f"cam{hz:g}" + ("_rt" if r["realtime"] else "")
            ok = abs(r["rate_hz"] - 30.0) <= 0.3 and r["jitter_p99_ms"] <= 3.0
            print(f"loop, cameras at {hz:g} Hz, {'SCHED_FIFO' if r['realtime'] else 'normal scheduler'}: control "
                  f"{r['rate_hz']:.2f} Hz, jitter p50 {r['jitter_p50_ms']:.2f} ms p99 {r['jitter_p99_ms']:.2f} ms max "
                  f"{r['jitter_max_ms']:.1f} ms, tick work p50 {r['work_p50_ms']:.2f} ms p99 {r['work_p99_ms']:.2f} ms, "
                  f"missed {r['missed']}, cameras {r['camera_rate_hz']:.1f} Hz (render {r['render_p50_ms']:.1f} ms), "
                  f"RTF {r['rtf']:.3f}, chunks {r['chunks_accepted']} -> "
                  f"{'meets' if ok else 'MISSES'} 30.0+-0.3 Hz / p99<=3 ms", flush=True)
            out.update({f"{tag}_control_hz": r["rate_hz"], f"{tag}_jitter_p50_ms": r["jitter_p50_ms"],
                        f"{tag}_jitter_p99_ms": r["jitter_p99_ms"], f"{tag}_jitter_max_ms": r["jitter_max_ms"],
                        f"{tag}_tick_work_p50_ms": r["work_p50_ms"], f"{tag}_tick_work_p99_ms": r["work_p99_ms"],
                        f"{tag}_missed_deadlines": r["missed"], f"{tag}_camera_rate_hz": r["camera_rate_hz"],
                        f"{tag}_rtf": r["rtf"], f"{tag}_meets_target": ok})
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))


if __name__ == "__main__":
    main()
