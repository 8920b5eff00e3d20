"""DAgger over the real loop, every part an OS process on a Zenoh router: ``robot_sim`` (``sim_service``: the
robot_sim service whose status also carries the scene), ``inference`` (``--checkpoint``; or ``policy_service``
with a bad policy) and, per failure, ``teleop`` (the synthetic operator replaying the recovery, ``--record``).

Per seed: reset over the episode API; poll the status (score, subtasks, held, scene) into the ``FailureDetector``
while the policy drives; on a failure plan the recovery from the scene the robot reports (``plan_recovery`` in a
local shadow simulator), write it as an expert episode, start the teleop service on it, ask for the takeover over
its HTTP API (``POST /v1/takeover``; ``--auto-request`` re-aligns a preview the policy moved away from), wait for the
operator's motion to be delivered, release (``POST /v1/release``), stop teleop. The episode written to the store
is the robot's observation stream of the episode (policy part + intervention part; ``intervention`` = the robot
ran that tick in mode teleop), with the teleop recorder's operator packets matched by observation.
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.teleop.recorder import load_signals
from shared import action_layout as al
from shared.bus import BusSettings, Subscriber, open_session, request
from shared.episodes import EpisodeStore
from shared.keys import Keys
from shared.messages import Observation
from training.dagger.config import DaggerConfig
from training.dagger.detector import FailureDetector, TaskSample
from training.dagger.ledger import append_attempt, done_seeds, summarize
from training.dagger.lockstep import Step, record, takeover_step_ratio
from training.dagger.procs import Service, bus_env, free_port, http, wait_for
from training.dagger.recovery import plan_recovery
from training.dagger.scene import SceneState

POLL_S = 0.05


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

    def _recover(self, failure, scene: SceneState) -> None:
        r, c = self.result, self.ctx
        r.update(detector_reason=failure.reason, detector_step=failure.step, detector_detail=failure.detail)
        budget = int(round(self.cfg.recovery_budget_s / self.cfg.runtime.control_dt))
        plan = plan_recovery(c.shadow, scene, budget, self.cfg.strategies)
        r.update(plan_ok=plan.ok, plan_strategy=plan.strategy, plan_detail=plan.detail, plan_steps=len(plan.actions))
        if not plan.ok or not len(plan.actions):
            r["end"] = "no recovery plan applies: " + plan.detail
            return
        index = c.write_plan(np.vstack([np.asarray(scene.command)[None], plan.actions]), self.task, self.seed)
        op = self.cfg.operator
        teleop = Service("services.teleop", "--robot-id", c.robot_id, "--operator-id", op.operator_id, "--port", "0",
                         "--source", "synthetic", "--expert-store", str(c.plans.root), "--expert-episode",
                         str(index), "--synthetic", op.synthetic, "--synthetic-seed", str(op.seed + self.seed),
                         "--synthetic-still-s", str(max(op.still_s, 0.5)), "--record", str(c.staging),
                         env=c.env, log_dir=c.logs)
        try:
            url = teleop.wait_line("READY", 120.0).split()[1]
            self._takeover(url, r)
        finally:
            teleop.stop(15.0)

    def _takeover(self, url: str, r: dict) -> None:
        """The detector's trigger: the operator's own takeover request (HTTP), sent once it previews; the robot
        judges the preview against its command (pre-alignment) and engages or rejects (asked again)."""
        health = lambda: http(url + "/healthz")[1].get("takeover", {})  # noqa: E731
        phase = lambda: health().get("phase")  # noqa: E731
        wait_for(lambda: phase() == "preview", 30.0, "the operator's preview")
        deadline, r["takeover_requests"] = time.monotonic() + self.cfg.engage_timeout_s + 5.0, 0
        while phase() != "engaged":
            if time.monotonic() > deadline:
                r["end"] = f"takeover not engaged: {health().get('last_reason') or 'no answer'}"
                return
            if phase() == "preview" and http(url + "/v1/takeover", "POST")[0] == 202:
                r["takeover_requests"] += 1
            time.sleep(0.1)

        def delivered() -> bool:
            inp = http(url + "/healthz")[1].get("input", {})
            return inp.get("pending") == 0 and inp.get("delivered", 0) > 0

        try:
            wait_for(delivered, self.cfg.recovery_budget_s + 10.0, "the operator's motion", interval=0.2)
            r["end"] = "released"
        except TimeoutError:
            r["end"] = "recovery budget spent"
        r["release_http"] = http(url + "/v1/release", "POST")[0]
        wait_for(lambda: phase() != "engaged", 10.0, "the release")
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
                           config: DaggerConfig = DaggerConfig(), progress=None) -> dict:
    seen = done_seeds(store, task)
    todo, skipped = [int(s) for s in seeds if int(s) not in seen], [int(s) for s in seeds if int(s) in seen]
    results, t0 = [], time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="dagger-loop-") as work:
        c = Loop(config, Path(work))
        cams = ("--camera-hz", "10") if config.render else ("--no-render", "--camera-hz", "0")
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
