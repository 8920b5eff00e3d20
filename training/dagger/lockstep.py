"""DAgger collection in one process, tick by tick: the policy drives a ``MujocoRobot`` through the same
``RobotRuntime`` the robot_sim service runs (chunks as ``ActionChunk`` messages, teleop commands and takeover
events through its inbox and mux, its safety layer on every command), a ``FailureDetector`` watches the task
status, and on a failure a ``RecoveryOperator`` takes over through the teleop session (pre-alignment, eq. (20)),
replays the recovery planned from the current state, and releases. Two-phase: the operator lines up with the
robot's command and takes over holding still; the recovery is planned from the held robot (its physics state and
the command at t_take, tried in the shadow first) and the operator's motion continues from there, so a policy
still moving until t_take does not shift the recovery (measured: an untrained checkpoint moving at the rate limit,
pick_place, 0/1 recovered when planned at detection, 3/3 planned at t_take).

    summary = collect_dagger(policy, "open_box", range(200000, 200010), EpisodeStore("data/dagger"), DaggerConfig())

The episode (policy part + intervention part) is buffered and written at its end by the teleop service's
``DaggerRecorder`` (one atomic commit; ``intervention`` True exactly on the ticks the robot ran in mode teleop;
the operator's raw packets in ``signals.parquet``). Only successful recoveries are kept unless ``keep_failed``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from typing import Any, Iterable

import numpy as np

from robot_runtime import RobotRuntime
from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.teleop.recorder import DaggerRecorder
from shared import action_layout as al
from shared.episodes import EpisodeStore
from shared.messages import JointCommand, Observation, TakeoverEvent
from training.dagger.config import DaggerConfig
from training.dagger.detector import FailureDetector
from training.dagger.ledger import append_attempt, done_seeds, summarize
from training.dagger.operator import RecoveryOperator, SimClock
from training.dagger.policies import as_chunk_fn
from training.dagger.recovery import plan_recovery
from training.dagger.scene import capture, task_sample

log = logging.getLogger("ew2d.dagger")
RATE_LIMIT = al.MAX_RATE * al.CONTROL_DT


@dataclass
class ListSink:
    """The runtime's sink in-process: the newest observation, every takeover decision."""

    obs: Observation | None = None
    events: list[TakeoverEvent] = field(default_factory=list)

    def observation(self, msg: Observation) -> None:
        self.obs = msg

    def status(self, msg) -> None:
        pass

    def takeover(self, msg: TakeoverEvent) -> None:
        self.events.append(msg)


@dataclass
class Step:
    obs: Observation  # what the robot saw before this tick's command
    action: np.ndarray  # the command the robot executed (after its safety layer)
    intervention: bool  # the robot ran this tick in mode teleop
    packet: Any = None  # the operator sample behind it (engaged ticks)


def takeover_step_ratio(steps: list[Step], k: int | None) -> float | None:
    """The largest per-tick command change from 5 ticks before the takeover to 30 after, over the safety rate
    limit (<= 1: the robot's limiter never had to act there)."""
    if k is None:
        return None
    acts = np.array([s.action for s in steps[max(0, k - 5):k + 30]])
    return round(float((np.abs(np.diff(acts, axis=0)) / RATE_LIMIT).max()), 4) if len(acts) > 1 else 0.0


class LockstepEpisode:
    """One seed: rollout, detection, takeover, recovery, release. ``run()`` -> (steps, result dict)."""

    def __init__(self, infer, task: str, seed: int, config: DaggerConfig, robot: MujocoRobot, shadow: MujocoRobot):
        self.infer, self.task, self.seed, self.cfg = infer, task, int(seed), config
        self.robot, self.shadow = robot, shadow
        self.clock = SimClock()
        self.sink = ListSink()
        info = robot.reset(task, seed)
        self.max_steps = int(info["max_steps"])
        self.runtime = RobotRuntime(robot, config.runtime, self.sink, frames=self._frames, clock=self.clock.s)
        self.detector = FailureDetector(config.detector_for(task), self.max_steps)
        self.operator: RecoveryOperator | None = None
        self.steps: list[Step] = []
        self.result: dict = {"task": task, "seed": self.seed, "detector_reason": None, "takeover_step": None}
        self._events_seen = 0
        self._last_chunk = -10 ** 9
        self._deadline = self._engage_by = 0  # episode steps: the recovery ends by / the takeover engages by

    def _frames(self) -> dict:
        return self.robot.read_cameras() if self.cfg.render else {}

    def run(self) -> tuple[list[Step], dict]:
        t0, rid = time.perf_counter(), self.cfg.runtime.robot_id
        budget = int(round(self.cfg.recovery_budget_s / self.cfg.runtime.control_dt))
        prev: Observation | None = None
        while True:
            k = self.runtime.tick_index
            obs = self.sink.obs
            if obs is not None and self.runtime.mux.source == "policy" and k - self._last_chunk >= self.cfg.chunk_every:
                self.runtime.submit_chunk(self.infer(obs))
                self._last_chunk = k
            if self.operator is not None:
                self._operator_tick(obs, rid)
            self.runtime.tick()
            self._forward_events()
            teleop = self.runtime.mode == "teleop"
            if prev is not None:
                packet = self.operator.session.hygiene.gate.packet if teleop and self.operator else None
                self.steps.append(Step(prev, self.runtime.last_sent.copy(), teleop, packet))
            if teleop and self.result["takeover_step"] is None:
                self.result["takeover_step"] = len(self.steps) - 1
            prev = self.sink.obs
            self.clock.advance(self.cfg.runtime.control_dt)
            if self._finished(budget):
                break
        status = self.robot.task_status()
        self.result.update(success=bool(status["success"]), score=int(status["score"]), steps=len(self.steps),
                           intervention_steps=sum(s.intervention for s in self.steps), wall_s=time.perf_counter() - t0,
                           **self._takeover_figures())
        return self.steps, self.result

    def _finished(self, budget: int) -> bool:
        step = self.runtime.episode_step
        if step > self.max_steps + 2 * budget:  # a release that never lands (cannot happen: the mux accepts it)
            self.result.setdefault("end", "stopped: the episode ran past every budget")
            return True
        if self.operator is None:
            sample = task_sample(self.robot)
            if sample.success:
                return True
            failure = self.detector.update(sample)
            if failure is not None:
                self._start_recovery(failure)
            return step >= self.max_steps and failure is None
        s, engaged = self.operator.session, self.result["takeover_step"] is not None
        if not engaged:
            if step > self._engage_by:
                self.result["end"] = f"takeover not engaged within {self.cfg.engage_timeout_s} s (phase {s.phase}, " \
                                     f"{s.last_reason or 'no reason'})"
                return True
            return False
        if self.runtime.mode != "teleop":
            self.result.setdefault("end", "released")
            return True
        if s.phase != "engaged":
            return False
        if not self.operator.moving:
            if not self._plan_at_takeover(budget):
                s.release()
        elif step >= self._deadline:
            s.release()
            self.result["end"] = "recovery budget spent"
        elif self.operator.done:
            s.release()
        return False

    def _start_recovery(self, failure) -> None:
        """The operator lines up with the robot's command and takes over, holding still (two-phase: the plan
        comes once the robot is held, ``_plan_at_takeover``)."""
        self.result.update(detector_reason=failure.reason, detector_step=failure.step, detector_detail=failure.detail)
        op_cfg = replace(self.cfg.operator, seed=self.cfg.operator.seed + self.seed)
        self.operator = RecoveryOperator.holding(self.runtime.last_sent, self.clock, op_cfg,
                                                 hold_s=self.cfg.engage_timeout_s + 1.0)
        dt = self.cfg.runtime.control_dt
        self._engage_by = self.runtime.episode_step + int(round(self.cfg.engage_timeout_s / dt))

    def _plan_at_takeover(self, budget: int) -> bool:
        """Plan from the held robot (its state, the command at t_take); False when no strategy succeeds."""
        r = self.result
        take = self.operator.session.retargeter.anchor.command
        state = capture(self.robot, command=take)
        t = time.perf_counter()
        plan = plan_recovery(self.shadow, state, budget, self.cfg.strategies)
        r.update(plan_ok=plan.ok, plan_strategy=plan.strategy, plan_detail=plan.detail, plan_steps=len(plan.actions),
                 plan_s=round(time.perf_counter() - t, 3), plan_step=self.runtime.episode_step)
        if not plan.ok or len(plan.actions) == 0:
            r["end"] = "no recovery plan applies: " + plan.detail
            return False
        self.operator.begin_motion(plan.actions, take)
        self._deadline = self.runtime.episode_step + budget
        return True

    def _operator_tick(self, obs: Observation | None, rid: str) -> None:
        s = self.operator.session
        if obs is not None:
            s.on_observation(obs.last_command, obs.mode)
        out = s.step(self.operator.source.poll())
        src = f"teleop/{self.operator.config.operator_id}"
        if out.command is not None:
            self.runtime.submit_teleop(JointCommand.create(source=src, robot_id=rid, q_target=out.command))
        for kind, reason in out.events:
            self.runtime.submit_takeover(TakeoverEvent.create(source=src, robot_id=rid, kind=kind, reason=reason,
                                                              operator_id=self.operator.config.operator_id))

    def _forward_events(self) -> None:
        """The robot's decisions back to the operator's session (as the bus does for the teleop node)."""
        new, self._events_seen = self.sink.events[self._events_seen:], len(self.sink.events)
        for ev in new:
            if self.operator is not None:
                self.operator.session.on_event(ev.kind, ev.operator_id, ev.reason)

    def _takeover_figures(self) -> dict:
        """How the takeover went: the largest per-tick command change around it (vs the safety rate limit),
        the robot's decisions, the session's counters."""
        out: dict = {"takeover_step_ratio": takeover_step_ratio(self.steps, self.result["takeover_step"])}
        if self.operator is not None:
            c = self.operator.session.counters
            out.update(requests=int(c["requests"]), rejected=int(c["robot_rejected"]), realigned=int(c["realigned"]),
                       engagements=int(c["engagements"]))
        out["safety_rate_limited"] = int(self.runtime.safety.counters["rate_limited"])
        return out


def record(store: EpisodeStore, steps: list[Step], result: dict, config: DaggerConfig, policy_id: str) -> int | None:
    """Write the buffered episode with the DaggerRecorder (one commit); returns its index."""
    rec = DaggerRecorder(store.root, fps=store.info.get("fps", al.CONTROL_HZ))
    meta = {"generator": "dagger", "policy_id": policy_id, "detector_reason": result.get("detector_reason"),
            "detector_step": result.get("detector_step"), "takeover_step": result.get("takeover_step"),
            "recovered": bool(result["success"]), "plan_strategy": result.get("plan_strategy"),
            "operator_config": config.operator.synthetic, "score": result["score"]}
    first = steps[0].obs
    rec.begin(config.runtime.robot_id, config.operator.operator_id, first.instruction, result["task"],
              result["seed"], extra_meta=meta)
    try:
        for s in steps:
            rec.add(s.obs, s.action, s.packet, intervention=s.intervention)
    except BaseException:
        rec.abort()
        raise
    return rec.end(bool(result["success"]), reason=result.get("end", ""))


def collect_dagger(policy, task: str, seeds: Iterable[int], store: EpisodeStore,
                   config: DaggerConfig = DaggerConfig(), progress=None) -> dict:
    """Collect one DAgger episode per seed (seeds the store has seen are skipped); returns the summary.
    ``progress(result)`` is called after each episode."""
    hw = config.image_hw_for(policy)
    infer, policy_id = as_chunk_fn(policy, device=config.policy_device, seed=config.policy_seed)
    seen = done_seeds(store, task)
    todo = [int(s) for s in seeds if int(s) not in seen]
    skipped = [int(s) for s in seeds if int(s) in seen]
    sim = SimConfig(robot_id=config.runtime.robot_id, task=task, render=config.render, image_hw=hw,
                    cameras=config.cameras, seed=todo[0] if todo else 0)
    results, t0 = [], time.perf_counter()
    with MujocoRobot(sim) as robot, MujocoRobot(sim.with_(render=False)) as shadow:
        for seed in todo:
            steps, result = LockstepEpisode(infer, task, seed, config, robot, shadow).run()
            keep = result.get("takeover_step") is not None and (result["success"] or config.keep_failed)
            result["stored_index"] = record(store, steps, result, config, policy_id) if keep and steps else None
            result["wall_s"] = round(time.perf_counter() - t0 - sum(r["wall_s"] for r in results), 3)
            append_attempt(store, result)
            results.append(result)
            if progress is not None:
                progress(result)
    return {**summarize(results, skipped, time.perf_counter() - t0), "task": task, "policy_id": policy_id,
            "results": results}
