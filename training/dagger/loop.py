"""DAgger over the real loop, every part an OS process on a Zenoh router: ``robot_sim`` (``sim_service``: the
robot_sim service whose status also carries the scene), ``inference`` (``--checkpoint``; or ``policy_service``
with a bad policy) and, per failure, ``teleop`` twice (the synthetic operator, ``--record``).

Per seed: reset over the episode API; poll the status (score, subtasks, held, scene) into the ``FailureDetector``
while the policy drives; on a failure start teleop A on a still episode at the robot's command and ask for the
takeover over its HTTP API (``POST /v1/takeover``: the robot judges A's preview against its command); once the
robot is held, plan the recovery from the scene it reports (``plan_recovery`` in a local shadow simulator), write
it as an expert episode and start teleop B on it with the same operator id (its preview is executed as the hold:
it is anchored at the held command), cut A off, request with B, wait for B's motion to be delivered, release
(``POST /v1/release``), stop teleop. The policy moving during teleop's start-up (~2 s) so no longer shifts the
recovery (pick_place, drift policy, 3 seeds: 1/3 recovered planning at detection, 3/3 planning from the hold). The episode written to the store
is the robot's observation stream of the episode (policy part + intervention part; ``intervention`` = the robot
ran that tick in mode teleop), with the teleop recorder's operator packets matched by observation.
"""

from __future__ import annotations

import contextlib
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.teleop.recorder import load_signals
from shared.bus import BusSettings, Subscriber, open_session, request
from shared.episodes import EpisodeStore
from shared.keys import Keys
from shared.messages import Observation
from training.dagger.config import DaggerConfig
from training.dagger.detector import FailureDetector, TaskSample
from training.dagger.ledger import append_attempt, done_seeds, summarize
from training.dagger.lockstep import Step, record, takeover_step_ratio
from training.dagger.procs import http
from training.processes import Service, bus_env, free_port, wait_for
from training.dagger.recovery import plan_recovery
from training.dagger.scene import SceneState

POLL_S = 0.05
MAX_STILL_S = 30.0  # the holding operator's still time before and after its (still) episode: 60 s in all


def _phase(url: str) -> str:
    return http(url + "/healthz")[1].get("takeover", {}).get("phase", "")


class ObsLog:
    """Every observation of one robot (the robot publishes latest-only: a slow link skips some, counted)."""

    def __init__(self, session, keys: Keys, robot_id: str):
        self.lock, self.obs = threading.Lock(), {}
        self.sub = Subscriber(session, keys.robot_obs(robot_id), Observation, self._on)

    def _on(self, msg: Observation, _key) -> None:
        with self.lock:
            self.obs[msg.header.seq] = msg

    def since(self, tick: int) -> list[Observation]:
        with self.lock:
            return [self.obs[k] for k in sorted(self.obs) if k >= tick]

    def clear(self) -> None:
        with self.lock:
            self.obs.clear()


class ProcessEpisode:
    def __init__(self, ctx: "Loop", task: str, seed: int):
        self.ctx, self.task, self.seed, self.cfg = ctx, task, int(seed), ctx.cfg
        self.result: dict = {"task": task, "seed": self.seed, "detector_reason": None, "takeover_step": None}

    def status(self) -> dict:
        return request(self.ctx.session, self.ctx.keys.robot_episode(self.ctx.robot_id), {"op": "status"}, timeout=10.0)

    def run(self) -> tuple[list[Step], dict]:
        t0, c = time.perf_counter(), self.ctx
        reply = request(c.session, c.keys.robot_episode(c.robot_id), {"op": "reset", "task": self.task,
                                                                         "seed": self.seed}, timeout=30.0)
        start_tick, max_steps = int(reply["tick"]), int(reply["reset"]["max_steps"])
        detector = FailureDetector(self.cfg.detector_for(self.task), max_steps)
        while True:
            st = self.status()
            if st["success"] or st["step"] >= max_steps:
                break
            failure = detector.update(TaskSample.from_status(st))
            if failure is not None:
                self._recover(failure, SceneState.from_dict(st["scene"]))
                break
            time.sleep(POLL_S)
        end = self.status()
        steps = self._steps(c.obs.since(start_tick), int(end["tick"]))
        flags = [s.intervention for s in steps]
        k = flags.index(True) if any(flags) else None
        self.result.update(success=bool(end["success"]), score=int(end["score"]), steps=len(steps),
                           intervention_steps=int(sum(flags)), wall_s=time.perf_counter() - t0, takeover_step=k,
                           takeover_step_ratio=takeover_step_ratio(steps, k),
                           ticks_missing=int(end["tick"]) - int(reply["tick"]) - len(steps))
        return steps, self.result

    def _teleop(self, index: int, still_s: float, seed: int) -> Service:
        c, op = self.ctx, self.cfg.operator
        return Service("services.teleop", "--robot-id", c.robot_id, "--operator-id", op.operator_id, "--port", "0",
                       "--source", "synthetic", "--expert-store", str(c.plans.root), "--expert-episode", str(index),
                       "--synthetic", op.synthetic, "--synthetic-seed", str(seed), "--synthetic-still-s",
                       str(still_s), "--record", str(c.staging), env=c.env, log_dir=c.logs)

    def _recover(self, failure, scene: SceneState) -> None:
        """Two-phase, as the lock-step collector: operator A lines up with the robot and takes over holding still;
        the recovery is planned from the held robot; operator B (the same operator id: the robot stays held)
        previews it from the held command, A is cut off (SIGKILL: no release), B's request engages, B's motion
        runs, B releases."""
        r, c = self.result, self.ctx
        r.update(detector_reason=failure.reason, detector_step=failure.step, detector_detail=failure.detail)
        seed = self.cfg.operator.seed + self.seed
        hold = self._teleop(c.write_plan(np.repeat(np.asarray(scene.command)[None], 2, 0), self.task, self.seed),
                            MAX_STILL_S, seed)
        motion = None
        try:
            url_a = hold.wait_line("READY", 120.0).split()[1]
            if not self._engage(url_a, r):
                return
            held = SceneState.from_dict(self.status()["scene"])  # command: the one the robot holds
            budget = int(round(self.cfg.recovery_budget_s / self.cfg.runtime.control_dt))
            plan = plan_recovery(c.shadow, held, budget, self.cfg.strategies)
            r.update(plan_ok=plan.ok, plan_strategy=plan.strategy, plan_detail=plan.detail,
                     plan_steps=len(plan.actions), plan_step=held.step)
            if not plan.ok or not len(plan.actions):
                r["end"] = "no recovery plan applies: " + plan.detail
                r["release_http"] = http(url_a + "/v1/release", "POST")[0]
                return
            index = c.write_plan(np.vstack([np.asarray(held.command)[None], plan.actions]), self.task, self.seed)
            motion = self._teleop(index, max(self.cfg.operator.still_s, 0.5), seed + 1)
            url_b = motion.wait_line("READY", 120.0).split()[1]
            wait_for(lambda: _phase(url_b) == "preview", 30.0, "operator B's preview")
            hold.proc.kill()  # no release on the way out: B takes the robot over from A's hold
            hold.proc.wait()
            if self._engage(url_b, r):
                self._run_motion(url_b, r)
        finally:
            hold.stop(15.0)
            if motion is not None:
                motion.stop(15.0)

    def _engage(self, url: str, r: dict) -> bool:
        """The detector's trigger: the operator's own takeover request (HTTP), sent once it previews; the robot
        judges the preview against its command (pre-alignment) and engages or rejects (asked again)."""
        wait_for(lambda: _phase(url) == "preview", 30.0, "the operator's preview")
        deadline = time.monotonic() + self.cfg.engage_timeout_s + 5.0
        while (phase := _phase(url)) != "engaged":
            if time.monotonic() > deadline:
                r["end"] = f"takeover not engaged: {http(url + '/healthz')[1]['takeover'].get('last_reason')}"
                return False
            if phase == "preview" and http(url + "/v1/takeover", "POST")[0] == 202:
                r["takeover_requests"] = r.get("takeover_requests", 0) + 1
            time.sleep(0.1)
        return True

    def _run_motion(self, url: str, r: dict) -> None:
        def delivered() -> bool:
            inp = http(url + "/healthz")[1].get("input", {})
            return inp.get("pending") == 0 and inp.get("delivered", 0) > 0

        try:
            wait_for(delivered, self.cfg.recovery_budget_s + 10.0, "the operator's motion", interval=0.2)
            r["end"] = "released"
        except TimeoutError:
            r["end"] = "recovery budget spent"
        r["release_http"] = http(url + "/v1/release", "POST")[0]
        wait_for(lambda: _phase(url) != "engaged", 10.0, "the release")
        time.sleep(0.3)  # the robot has executed the release; its next observations are in mode policy

    def _steps(self, obs: list[Observation], end_tick: int) -> list[Step]:
        """(observation before the tick, the command the robot executed at it, teleop?) per consecutive pair."""
        packets = self.ctx.packets()
        out = []
        for a, b in zip(obs, obs[1:]):
            if b.header.seq != a.header.seq + 1 or b.header.seq > end_tick:
                continue
            teleop = b.mode == "teleop"
            out.append(Step(a, np.asarray(b.last_command, np.float64), teleop,
                            packets.get(a.header.seq) if teleop else None))
        return out


class Loop:
    """The running processes and what every episode shares (bus session, shadow, plan and staging stores)."""

    def __init__(self, cfg: DaggerConfig, work: Path):
        self.cfg, self.robot_id, self.keys = cfg, cfg.runtime.robot_id, Keys.from_env()
        self.port = free_port()
        self.env = {**bus_env(self.port), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
        self.logs = work / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.plans, self.staging = EpisodeStore(work / "plans"), work / "teleop"
        self._seen_staged: set[int] = set()

    def write_plan(self, actions: np.ndarray, task: str, seed: int) -> int:
        with self.plans.begin_episode(source="R", task=task, seed=seed, generator="dagger_recovery_plan") as w:
            for a in actions:
                w.add_step(q=a, action=a)
        return int(w.committed_path.name.split("_")[-1])

    def packets(self) -> dict:
        """Operator packets of the teleop recordings not used yet, by the robot observation they answered."""
        if not (self.staging / "dataset.json").is_file():
            return {}
        store, out = EpisodeStore(self.staging, create=False), {}
        for i in store.episode_indices():
            if i in self._seen_staged:
                continue
            self._seen_staged.add(i)
            sig = load_signals(store.load(i))
            out.update({int(sig.obs_seq[t]): sig.packet(t) for t in range(len(sig)) if sig.has_packet[t]})
        return out


def collect_over_processes(checkpoint, bad_policy: str | None, task: str, seeds, store: EpisodeStore,
                           config: DaggerConfig = DaggerConfig(), progress=None, work_dir: Path | None = None) -> dict:
    """One episode per seed over the process loop; ``work_dir`` keeps the services' logs, the recovery plans and
    the teleop recordings (default: a temporary folder, removed at the end)."""
    seen = done_seeds(store, task)
    todo, skipped = [int(s) for s in seeds if int(s) not in seen], [int(s) for s in seeds if int(s) in seen]
    results, t0 = [], time.perf_counter()
    with (contextlib.nullcontext(str(work_dir)) if work_dir else tempfile.TemporaryDirectory(prefix="dagger-")) as work:
        c = Loop(config, Path(work))
        h, w = config.image_hw_for(checkpoint)
        cams = (("--camera-hz", "10", "--image-height", str(h), "--image-width", str(w)) if config.render
                else ("--no-render", "--camera-hz", "0"))
        policy = (("services.inference", "--checkpoint", str(checkpoint), "--port", "0", "--device",
                   config.policy_device) if checkpoint else ("training.dagger.policy_service", "--policy", bad_policy,
                                                             "--no-http"))
        with Service("shared.bus", "--listen", f"tcp/127.0.0.1:{c.port}", log_dir=c.logs) as router:
            router.wait_line("READY", 30.0)
            with Service("training.dagger.sim_service", "--robot-id", c.robot_id, "--task", task, "--port", "0",
                         "--status-hz", "30", *cams, env=c.env, log_dir=c.logs) as sim, \
                    Service(*policy, env=c.env, log_dir=c.logs) as inference, \
                    open_session(BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{c.port}"],
                                             multicast=False)) as session, \
                    MujocoRobot(SimConfig(task=task, render=False)) as shadow:
                sim.wait_line("READY", 120.0)
                inference.wait_line("READY", 120.0)
                c.session, c.shadow, c.obs = session, shadow, ObsLog(session, c.keys, c.robot_id)
                for seed in todo:
                    c.obs.clear()
                    steps, result = ProcessEpisode(c, task, seed).run()
                    keep = result.get("takeover_step") is not None and (result["success"] or config.keep_failed)
                    result["stored_index"] = record(store, steps, result, config, "processes") if keep else None
                    result["wall_s"] = round(result["wall_s"], 3)
                    append_attempt(store, result)
                    results.append(result)
                    if progress is not None:
                        progress(result)
                c.obs.sub.close()
    return {**summarize(results, skipped, time.perf_counter() - t0), "task": task, "loop": "processes",
            "results": results}
