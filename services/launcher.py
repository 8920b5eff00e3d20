"""Local launcher: the full loop without docker -- an embedded zenoh router plus every service, as OS processes.

    python -m services.launcher [--duration S] [--until-chunks N] [--only robot_sim,inference] [--listen tcp/127.0.0.1:7447]
                                [--expert-store DIR] [--episodes N [--seed-base S]]

Services whose package has no ``__main__`` yet are reported and skipped. teleop runs the synthetic operator (an
expert episode of ``--expert-store``, default ``EW2D_TELEOP_EXPERT_STORE``, replayed as a tracked person; it
previews, and takes over on ``POST http://127.0.0.1:8030/v1/takeover``) when that store holds an episode, else the
zenoh source (OperatorInput on the bus); an ``EW2D_TELEOP_SOURCE`` in the environment wins over both. Every child
gets the same bus settings (``EW2D_ZENOH_*``) pointing at the router. Ctrl-C (or --duration) stops everything.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from services.inference.settings import default_checkpoint
from shared.bus import BusSettings, Publisher, Subscriber, open_session, watch_alive
from shared.bus.settings import DEFAULT_ROUTER
from shared.episodes import EpisodeStore
from shared.keys import Keys
from shared.messages import Observation, RobotStatus
from training.eval.services import drive_episode
from training.policy.checkpoint import CheckpointError, read_metadata

SERVICES = ("robot_sim", "inference", "alignment", "teleop")
log = logging.getLogger("ew2d.launcher")


def _start_router(listen: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "shared.bus", "--listen", listen],
                            stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "READY" not in line:
        proc.kill()
        raise RuntimeError(f"embedded router did not start (said {line!r})")
    return proc


def service_args(name: str, expert_store: str) -> list[str]:
    """Extra flags of a service: teleop's input source (see the module docstring); logs the choice."""
    if name != "teleop" or os.environ.get("EW2D_TELEOP_SOURCE"):
        return []
    why = "no expert episode store given (--expert-store / EW2D_TELEOP_EXPERT_STORE)"
    if expert_store:
        try:
            n = len(EpisodeStore(expert_store, create=False))
            why = "" if n else f"the expert store {expert_store} holds no episode"
        except (OSError, ValueError) as e:
            why = f"the expert store is not usable ({e})"
    if why:
        log.info("teleop: %s: zenoh source (OperatorInput on the bus)", why)
        return ["--source", "zenoh"]
    log.info("teleop: synthetic operator replaying %s episode 0; take over with POST /v1/takeover", expert_store)
    return ["--source", "synthetic", "--expert-store", expert_store]


def policy_camera_env(environ: dict) -> dict[str, str]:
    """robot_sim's image size set to the resolution the served policy was trained at (its checkpoint's
    ``camera_hw``), unless the environment sets one; {} when inference serves no checkpoint."""
    if "EW2D_ROBOT_IMAGE_HEIGHT" in environ or "EW2D_ROBOT_IMAGE_WIDTH" in environ:
        return {}
    path = environ.get("EW2D_INFER_CHECKPOINT") or default_checkpoint()
    if not path or str(path).strip().lower() == "none":
        return {}
    try:
        h, w = json.loads(read_metadata(path)["config"])["camera_hw"]
    except (CheckpointError, KeyError, ValueError, TypeError) as e:
        log.warning("robot_sim image size: cannot read the policy checkpoint %s (%s); keeping the default", path, e)
        return {}
    log.info("robot_sim renders %dx%d, the resolution of the served policy %s", h, w, path)
    return {"EW2D_ROBOT_IMAGE_HEIGHT": str(h), "EW2D_ROBOT_IMAGE_WIDTH": str(w)}


class EpisodeRunner:
    """``--episodes``: once a robot is driven by the policy, runs the seeded episodes one after another over its
    episode queryable (in a thread), logs each one's score and success, and sets ``stop`` when all are done."""

    def __init__(self, session, keys: Keys, n: int, seed_base: int, stop: threading.Event,
                 max_steps: int | None = None):
        self.session, self.keys, self.n, self.seed_base, self.stop = session, keys, n, seed_base, stop
        self.max_steps = max_steps
        self.task = os.environ.get("EW2D_ROBOT_TASK", "open_box")
        self.results: list[dict] = []
        self.finished = False
        self._thread: threading.Thread | None = None

    def poll(self, statuses: dict[str, RobotStatus]) -> None:
        if self._thread is None:
            robot = next((r for r, st in statuses.items() if st.mode == "policy"), None)
            if robot is not None:
                self._thread = threading.Thread(target=self._run, args=(robot,), daemon=True, name="episodes")
                self._thread.start()

    def _run(self, robot: str) -> None:
        try:
            for i in range(self.n):
                if self.stop.is_set():
                    return
                r = drive_episode(self.session, self.keys, robot, self.task, self.seed_base + i,
                                  max_steps=self.max_steps)
                self.results.append(r)
                log.info("episode %d/%d (%s, seed %d): score %d/10, success %s, %d steps", i + 1, self.n,
                         self.task, r["seed"], r["score"], "yes" if r["success"] else "no", r["steps"])
            n_ok = sum(r["success"] for r in self.results)
            mean = sum(r["score"] for r in self.results) / max(1, len(self.results))
            log.info("episodes: %d/%d succeeded, mean score %.2f", n_ok, self.n, mean)
            self.finished = True
        except Exception as e:  # noqa: BLE001 - reported, and the loop stops with exit 1
            log.error("episodes stopped: %s", e)
        finally:
            self.stop.set()


def bus_self_check(settings: BusSettings, keys: Keys, timeout: float = 5.0) -> float:
    """Send one Observation from one session to another through the router; returns the latency in ms."""
    got = threading.Event()
    with open_session(settings) as rx, open_session(settings) as tx:
        sub = Subscriber(rx, keys.robot_obs("selfcheck"), Observation, lambda m, k: got.set())
        pub = Publisher(tx, keys.robot_obs("selfcheck"), Observation)
        zeros = np.zeros(24)
        t0 = time.perf_counter()
        while not got.is_set() and time.perf_counter() - t0 < timeout:
            pub.put(Observation.create(robot_id="selfcheck", q=zeros, dq=zeros, last_command=zeros))
            got.wait(0.1)
        sub.close()
        pub.close()
    if not got.is_set():
        raise RuntimeError("bus self-check failed: no message came back through the router")
    return (time.perf_counter() - t0) * 1e3


def summarize(status: RobotStatus) -> str:
    """One log line of a robot's status: mode, tick, active chunk, safety flags set, non-zero counters."""
    flags = [k for k, v in status.safety.model_dump().items() if v]
    counters = ", ".join(f"{k}={v}" for k, v in sorted(status.counters.items()) if v)
    return (f"robot {status.robot_id}: mode={status.mode} tick={status.tick} chunk={status.active_chunk_seq} "
            f"safety={','.join(flags) or 'ok'} | {counters}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: run until Ctrl-C)")
    ap.add_argument("--only", default="", help="comma-separated subset of " + ",".join(SERVICES) + " ('none': router only)")
    ap.add_argument("--listen", default=DEFAULT_ROUTER, help="router endpoint")
    ap.add_argument("--expert-store", default=os.environ.get("EW2D_TELEOP_EXPERT_STORE", ""),
                    help="expert EpisodeStore for teleop's synthetic operator (default EW2D_TELEOP_EXPERT_STORE)")
    ap.add_argument("--report-every", type=float, default=5.0, help="seconds between robot status lines")
    ap.add_argument("--until-chunks", type=int, default=0,
                    help="stop (exit 0) once a robot has accepted this many policy chunks; with --duration as the "
                         "deadline, exit 1 if none did by then (0: off)")
    ap.add_argument("--episodes", type=int, default=0,
                    help="run this many seeded episodes of the task once the policy drives the robot, print each "
                         "one's score and success, then stop (0: off)")
    ap.add_argument("--seed-base", type=int, default=100_000, help="--episodes: seeds seed-base, seed-base+1, ...")
    ap.add_argument("--max-steps", type=int, default=None, help="--episodes: step budget (default: the task's)")
    args = ap.parse_args(argv)
    if args.episodes < 0:
        ap.error("--episodes must be >= 0")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    wanted = [s for s in (args.only.split(",") if args.only else SERVICES) if s and s != "none"]
    unknown = set(wanted) - set(SERVICES)
    if unknown:
        ap.error(f"unknown services {sorted(unknown)}; valid: {', '.join(SERVICES)}")

    env = dict(os.environ, EW2D_ZENOH_MODE="client", EW2D_ZENOH_CONNECT=args.listen, EW2D_ZENOH_MULTICAST="false")
    env |= policy_camera_env(env)
    os.environ.update({k: env[k] for k in ("EW2D_ZENOH_MODE", "EW2D_ZENOH_CONNECT", "EW2D_ZENOH_MULTICAST")})
    settings, keys = BusSettings(), Keys.from_env()
    router = _start_router(args.listen)
    log.info("embedded router up on %s", args.listen)
    children: dict[str, subprocess.Popen] = {}
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    try:
        log.info("bus self-check: message through the router in %.1f ms", bus_self_check(settings, keys))
        for name in wanted:
            if importlib.util.find_spec(f"services.{name}.__main__") is None:
                log.warning("service %s is not implemented yet: skipped", name)
                continue
            children[name] = subprocess.Popen([sys.executable, "-m", f"services.{name}",
                                               *service_args(name, args.expert_store)], env=env)
            log.info("started %s (pid %d)", name, children[name].pid)
        with open_session(settings) as session:
            watcher = watch_alive(session, keys, lambda s, i, up: log.info("%s/%s %s", s, i, "up" if up else "down"))
            statuses: dict[str, RobotStatus] = {}
            status_sub = Subscriber(session, keys.robot_status("*"), RobotStatus,
                                    lambda m, k: statuses.__setitem__(m.robot_id, m))
            t0 = last_report = time.monotonic()
            reached = False
            episodes = EpisodeRunner(session, keys, args.episodes, args.seed_base, stop,
                                                                     args.max_steps) if args.episodes else None
            while not stop.is_set() and (args.duration <= 0 or time.monotonic() - t0 < args.duration):
                for name, proc in children.items():
                    if proc.poll() is not None:
                        log.error("service %s exited with code %s", name, proc.returncode)
                        stop.set()
                done = [st for st in list(statuses.values())
                        if args.until_chunks and st.counters.get("chunks_accepted", 0) >= args.until_chunks]
                if episodes is not None:
                    episodes.poll(statuses)
                if done or time.monotonic() - last_report >= args.report_every:
                    last_report = time.monotonic()
                    for status in list(statuses.values()):
                        log.info("%s", summarize(status))
                if done:
                    log.info("robot %s accepted %d chunks: stopping (--until-chunks %d)", done[0].robot_id,
                             done[0].counters["chunks_accepted"], args.until_chunks)
                    reached = True
                    break
                stop.wait(0.2)
            status_sub.close()
            watcher.undeclare()
        failed = [n for n, p in children.items() if p.poll() not in (None, 0)]
        if episodes is not None and not episodes.finished:
            log.error("stopped after %d of %d episodes", len(episodes.results), args.episodes)
            return 1
        if args.until_chunks and not reached:
            log.error("no robot accepted %d chunks before the deadline", args.until_chunks)
            return 1
        return 1 if failed else 0
    finally:
        for proc in [*children.values(), router]:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in [*children.values(), router]:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.info("loop stopped")


if __name__ == "__main__":
    sys.exit(main())
