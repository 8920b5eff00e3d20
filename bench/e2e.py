"""End-to-end benchmark of the running loop: router + robot_sim (MuJoCo, three cameras) + inference, every one a
real OS process on loopback, then a short fault pass.

    .venv/bin/python bench/e2e.py [--seconds 12] [--checkpoint PATH|none] [--camera-hz 30] [--render-threads 1] [--bad-inputs 500]

Latency, from the messages' own stamps (one machine, one clock):
  - obs -> chunk:   chunk.header.stamp_ns (inference publishes it) - chunk.obs_stamp_ns (the observation it answers)
  - obs -> command: the stamp of the observation of the tick k whose command first came from that chunk - the
    observation's stamp. k and the chunk are the robot's own evidence: with a status every tick, chunks_accepted
    rises by one at tick k and chunk_steps_skipped by k - obs_seq - 1 (the executor skips the steps already in
    the past), so obs_seq = k - 1 - that rise. A tick's observation is stamped right after its command was sent.
Messages lost: gaps in the observation seq (the global tick) seen by this client, and the robot's own count of
observations its latest-only publisher replaced before sending (obs_dropped_by_bus).
Fault pass (each must end with the policy driving again, no service restarted unless it is the one killed):
malformed payloads on every robot / inference topic and the episode queryable; kill -9 inference + a new
process; kill -9 router + a new one on the same port. The robot's safe stop is set to 30 s so the restarts fall
in its hold (a stopped robot waits for a reset; the inference service does not serve it, by design).
Default policy: the shipped checkpoint (what the main job serves). Target: obs -> command p95 <= 80 ms on this CPU. Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, whatever the installed packages

import numpy as np  # noqa: E402
import zenoh  # noqa: E402

from bench._common import free_port  # noqa: E402
from services.launcher import policy_camera_env  # noqa: E402
from shared import codec  # noqa: E402
from shared.bus import BusSettings, Subscriber, open_session  # noqa: E402
from shared.keys import Keys  # noqa: E402
from shared.messages import ActionChunk, JointCommand, Observation, RobotStatus, TakeoverEvent  # noqa: E402
from tools.bad_payloads import flood_payloads  # noqa: E402
from training.processes import Service, bus_env  # noqa: E402

ROBOT, KEYS, DT = "bench0", Keys(), 1 / 30
DEFAULT_CKPT = Path("models/policy-default.safetensors")
Z = np.zeros(24)


class Recorder:
    """A client session of the router keeping (seq, stamp, mode) of every observation (header only: the images
    are not decoded), every RobotStatus and every ActionChunk of the robot."""

    def __init__(self, port: int):
        self.session = open_session(BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], multicast=False))
        self.lock = threading.Lock()
        self.obs: dict[int, tuple[int, str]] = {}  # seq -> (stamp_ns, mode)
        self.status: list[RobotStatus] = []
        self.chunks: list[ActionChunk] = []
        self._raw = self.session.declare_subscriber(KEYS.robot_obs(ROBOT), self._on_obs)
        self._subs = [Subscriber(self.session, KEYS.robot_status(ROBOT), RobotStatus, self._add(self.status)),
                      Subscriber(self.session, KEYS.robot_chunk(ROBOT), ActionChunk, self._add(self.chunks))]

    def _on_obs(self, sample) -> None:
        h = codec.unpack_plain(sample.payload.to_bytes())
        with self.lock:
            self.obs[int(h["header"]["seq"])] = (int(h["header"]["stamp_ns"]), str(h.get("mode", "")))

    def _add(self, lst):
        def add(msg, _key):
            with self.lock:
                lst.append(msg)
        return add

    def last(self) -> RobotStatus | None:
        with self.lock:
            return self.status[-1] if self.status else None

    def wait(self, pred, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            st = self.last()
            if st is not None and pred(st):
                return st
            time.sleep(0.02)
        raise TimeoutError(f"{what}: not within {timeout:.0f} s (last status: {self.last()})")

    def close(self) -> None:
        for s in self._subs:
            s.close()
        self._raw.undeclare()
        self.session.close()


def latencies(rec: Recorder, t0_ns: int, t1_ns: int) -> dict:
    """obs -> chunk and obs -> command (ms and ticks) of the chunks answering observations stamped in the window."""
    with rec.lock:
        obs, status, chunks = dict(rec.obs), list(rec.status), list(rec.chunks)
    to_chunk = [(c.header.stamp_ns - c.obs_stamp_ns) / 1e6 for c in chunks if t0_ns <= c.obs_stamp_ns <= t1_ns]
    to_cmd, ticks, answered = [], [], {c.obs_seq for c in chunks}
    matched = 0
    status.sort(key=lambda s: s.tick)
    for a, b in zip(status, status[1:]):
        d = {n: b.counters.get(n, 0) - a.counters.get(n, 0) for n in
             ("chunks_accepted", "chunk_steps_skipped", "chunk_obs_unknown", "chunks_received")}
        if b.tick != a.tick + 1 or d["chunks_accepted"] != 1 or d["chunks_received"] != 1 or d["chunk_obs_unknown"]:
            continue  # a status missed, two chunks in one tick, or a chunk the robot could not place: ambiguous
        k = b.tick
        seq = k - 1 - d["chunk_steps_skipped"]
        if seq in obs and k in obs and t0_ns <= obs[seq][0] <= t1_ns:
            to_cmd.append((obs[k][0] - obs[seq][0]) / 1e6)
            ticks.append(k - seq)
            matched += seq in answered  # a chunk answering that observation was published: the placing checks out
    seqs = sorted(s for s, (stamp, _) in obs.items() if t0_ns <= stamp <= t1_ns)
    span = (obs[seqs[-1]][0] - obs[seqs[0]][0]) / 1e9 if len(seqs) > 1 else float("nan")
    return {"to_chunk": to_chunk, "to_cmd": to_cmd, "ticks": ticks, "matched": matched, "obs_lost": int(np.sum(np.diff(seqs) - 1)),
            "control_hz": (seqs[-1] - seqs[0]) / span if len(seqs) > 1 else float("nan")}


def bad_input_fault(stack: "Stack", n: int) -> dict:
    """``n`` malformed payloads over the obs / chunk / teleop-command / takeover keys and the episode queryable."""
    rec = stack.rec
    before = rec.last()
    examples = {KEYS.robot_obs(ROBOT): Observation.create(robot_id=ROBOT, q=Z, dq=Z, last_command=Z),
                KEYS.robot_chunk(ROBOT): ActionChunk.create(robot_id=ROBOT, obs_seq=0, obs_stamp_ns=0,
                                                            actions=np.zeros((50, 24))),
                KEYS.robot_teleop_cmd(ROBOT): JointCommand.create(robot_id=ROBOT, q_target=Z),
                KEYS.robot_takeover(ROBOT): TakeoverEvent.create(robot_id=ROBOT, kind="request")}
    per_key, sent_robot = n // (len(examples) + 1), 0
    for i, (key, ex) in enumerate(examples.items()):
        for _case, data in flood_payloads(ex, per_key, seed=i):
            rec.session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)
            sent_robot += key != KEYS.robot_obs(ROBOT)
    queries = [d for _c, d in flood_payloads(JointCommand.create(robot_id=ROBOT, q_target=Z), n - 4 * per_key)]
    errors = sum(1 for q in queries for r in rec.session.get(KEYS.robot_episode(ROBOT), payload=q, timeout=5.0)
                 if r.ok is None or b"error" in r.ok.payload.to_bytes())
    after = rec.wait(lambda s: s.counters.get("bad_messages", 0) >= before.counters.get("bad_messages", 0)
                     + sent_robot and s.counters["chunks_accepted"] >= before.counters["chunks_accepted"] + 3, 30.0,
                     "the robot counting the bad payloads and accepting chunks")
    return {"sent": 4 * per_key + len(queries), "robot_rejected": after.counters["bad_messages"]
            - before.counters.get("bad_messages", 0), "query_errors": errors,
            "survived": after.mode == "policy" and stack.alive()}


class Stack:
    def __init__(self, args):
        self.port, self.args, self.rec = free_port(), args, None
        self.env = bus_env(self.port)
        ckpt_env = {"EW2D_INFER_CHECKPOINT": args.checkpoint or "none"}
        self.camera_env = policy_camera_env(ckpt_env)
        self.services: dict[str, Service] = {}

    def start(self, name: str) -> Service:
        a = self.args
        if name == "router":
            svc = Service("shared.bus", "--listen", f"tcp/127.0.0.1:{self.port}", name="router")
        elif name == "robot_sim":
            svc = Service("services.robot_sim", "--robot-id", ROBOT, "--camera-hz", str(a.camera_hz), "--no-http",
                          "--status-hz", "30", "--stop-after-s", "30", "--render-threads", str(a.render_threads),
                          name="robot_sim",
                          env={**self.env, **self.camera_env, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"})
        else:
            ck = ("--checkpoint", "none" if a.checkpoint is None else a.checkpoint)
            svc = Service("services.inference", *ck, "--no-http", "--device", "cpu", "--instance", "bench",
                          name="inference", env=self.env)
        self.services[name] = svc
        svc.wait_line("READY", a.startup_timeout)
        return svc

    def kill(self, name: str) -> None:
        svc = self.services.pop(name)
        svc.proc.send_signal(signal.SIGKILL)
        svc.proc.wait(10)

    def alive(self) -> bool:
        return all(s.proc.poll() is None for s in self.services.values())

    def close(self) -> None:
        if self.rec is not None:
            self.rec.close()
        for s in reversed(list(self.services.values())):
            s.stop()


def restart_fault(stack: Stack, name: str) -> dict:
    """kill -9 ``name``, start a new one; the loop must come back (chunks accepted, policy mode)."""
    before = stack.rec.last()
    pids = {n: s.proc.pid for n, s in stack.services.items() if n != name}
    t0 = time.time_ns()
    stack.kill(name)
    if name == "router":
        stack.rec.close()
        stack.start("router")
        stack.rec = Recorder(stack.port)  # a fresh client of the new router
    else:
        stack.rec.wait(lambda s: s.mode == "hold", 15.0, "the robot holding")
        stack.start(name)
    after = stack.rec.wait(lambda s: s.mode == "policy" and s.counters["chunks_accepted"]
                           >= before.counters["chunks_accepted"] + 3, 90.0, f"the policy again after {name}")
    same = pids == {n: s.proc.pid for n, s in stack.services.items() if n != name}
    return {"recovered_s": round((after.header.stamp_ns - t0) / 1e9, 2), "holds": after.counters["watchdog_holds"]
            - before.counters["watchdog_holds"], "survived": same and stack.alive()}


def pct(xs, q) -> float:
    return round(float(np.percentile(xs, q)), 2) if len(xs) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=12.0, help="latency window once the policy drives")
    ap.add_argument("--checkpoint", default=str(DEFAULT_CKPT) if DEFAULT_CKPT.exists() else None,
                    help="policy checkpoint, or none for a fresh cpu-small model (default: the shipped policy, "
                         "which the main job serves, when the checkout has it)")
    ap.add_argument("--camera-hz", type=float, default=30.0)
    ap.add_argument("--render-threads", type=int, default=1,
                    help="robot_sim's software-rasteriser threads (0: Mesa's default, one per core)")
    ap.add_argument("--bad-inputs", type=int, default=500)
    ap.add_argument("--no-faults", action="store_true")
    ap.add_argument("--startup-timeout", type=float, default=180.0)
    args = ap.parse_args()
    stack = Stack(args)
    out = {"cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
           "image_hw": [int(v) for v in stack.camera_env.values()] or [240, 320], "camera_hz": args.camera_hz,
           "checkpoint": args.checkpoint or "none (fresh cpu-small)",
           "render_threads": args.render_threads}
    try:
        for name in ("router", "robot_sim", "inference"):
            stack.start(name)
        stack.rec = Recorder(stack.port)
        stack.rec.wait(lambda s: s.mode == "policy" and s.counters["chunks_accepted"] >= 3, args.startup_timeout,
                       "the policy driving the robot")
        t0 = time.time_ns()
        time.sleep(args.seconds)
        lat = latencies(stack.rec, t0, time.time_ns())
        st = stack.rec.last()
        out.update({"obs_to_chunk_ms_p50": pct(lat["to_chunk"], 50), "obs_to_chunk_ms_p95": pct(lat["to_chunk"], 95),
                    "obs_to_command_ms_p50": pct(lat["to_cmd"], 50), "obs_to_command_ms_p95": pct(lat["to_cmd"], 95),
                    "obs_to_command_ticks_p95": pct(lat["ticks"], 95), "chunks_n": len(lat["to_chunk"]),
                    "commands_n": len(lat["to_cmd"]), "commands_matched_n": lat["matched"], "control_hz": round(lat["control_hz"], 2),
                    "obs_lost": lat["obs_lost"], "obs_dropped_by_robot": st.counters.get("obs_dropped_by_bus", 0),
                    "missed_deadlines": st.counters.get("missed_deadlines", 0)})
        print(f"latency over {args.seconds:g} s ({out['chunks_n']} chunks, {out['commands_n']} placed): obs->chunk "
              f"p50 {out['obs_to_chunk_ms_p50']} ms p95 {out['obs_to_chunk_ms_p95']} ms; obs->command p50 "
              f"{out['obs_to_command_ms_p50']} ms p95 {out['obs_to_command_ms_p95']} ms -> "
              f"{'meets' if out['obs_to_command_ms_p95'] <= 80 else 'MISSES'} p95 <= 80 ms; control "
              f"{out['control_hz']} Hz, obs lost {out['obs_lost']}", flush=True)
        out["meets_p95_80ms"] = out["obs_to_command_ms_p95"] <= 80
        faults: dict[str, dict] = {}
        if not args.no_faults:
            for name, run in (("bad_inputs", lambda: bad_input_fault(stack, args.bad_inputs)),
                              ("inference_kill", lambda: restart_fault(stack, "inference")),
                              ("router_restart", lambda: restart_fault(stack, "router"))):
                try:
                    faults[name] = run()
                except (TimeoutError, RuntimeError) as e:
                    faults[name] = {"survived": False, "error": str(e)[:200]}
                print(f"fault {name}: {faults[name]}", flush=True)
        out.update({"faults_tried": len(faults), "faults_survived": sum(f["survived"] for f in faults.values()),
                    "bad_inputs": faults.get("bad_inputs", {}).get("sent", 0),
                    "inference_recovered_s": faults.get("inference_kill", {}).get("recovered_s"),
                    "router_recovered_s": faults.get("router_restart", {}).get("recovered_s")})
    finally:
        stack.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
