"""The robot runtime: one control tick at a time, generic over ``shared.hal.RobotInterface``.

Each tick (driven by ``DeadlineScheduler`` at the control rate): apply what arrived since the last tick
(takeover events, episode requests, the newest chunk, the newest teleop command) -> pick the command (policy plan,
teleop, hold, safe stop) -> safety layer -> ``send_joint_target`` (on a lock-step simulator this advances the
physics by one control period; a real driver returns at once) -> read the state -> hand the Observation (images
from the latest frames the grabber rendered off this thread) and, every few ticks, a RobotStatus to the sink.

Messages come in through ``submit_*`` (thread-safe; called from bus callbacks) and go out through ``sink``; the
runtime never touches the transport. Observation ``header.seq`` is the global tick; ``step`` counts ticks since
the last episode reset. Episode requests (``submit_episode``) run ``reset_episode`` / ``episode_status`` between
two ticks; only a ``shared.hal.EpisodicRobot`` can reset, any other robot answers with an error.

An episode starts clean: a chunk computed from an observation published before the reset (in flight while it ran)
is rejected (``chunks_pre_reset``), and when the frames come from a grabber (``on_reset`` invalidates them), no
observation is published until frames rendered after the reset exist (``obs_held_for_frames``): a policy never
sees the previous scene's images beside the new episode's state.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from concurrent.futures import Future
from typing import Callable

import numpy as np

from robot_runtime.config import COUNTERS, RuntimeConfig, Sink
from robot_runtime.episode import parse_request, plain
from robot_runtime.executor import ChunkExecutor
from robot_runtime.inbox import Inbox
from robot_runtime.mux import SourceMux, TakeoverDecision
from robot_runtime.safety import SafetyLayer, Watchdog
from shared.hal import EpisodicRobot, RobotInterface
from shared.kit import RateLimitedLog
from shared.messages import ActionChunk, JointCommand, Observation, RobotStatus, SafetyFlags, TakeoverEvent

log = logging.getLogger("ew2d.robot_runtime")


class RobotRuntime:
    def __init__(self, robot: RobotInterface, config: RuntimeConfig, sink: Sink,
                 frames: Callable[[], dict[str, np.ndarray]] | None = None,
                 clock: Callable[[], float] = time.monotonic, on_reset: Callable[[], None] | None = None):
        self.robot, self.cfg, self.sink, self.clock = robot, config, sink, clock
        self.frames = frames or (lambda: {})
        self.on_reset = on_reset  # after an episode reset: e.g. invalidate frames rendered before it
        self.executor = ChunkExecutor()
        self.mux = SourceMux(config.takeover_arm_tolerance, config.takeover_hand_tolerance)
        self.safety = SafetyLayer(robot.joint_limits(), config.control_dt, config.rate_scale)
        self.watchdog = Watchdog(config.hold_after_s, config.stop_after_s)
        self.inbox = Inbox()
        self.counters = {k: 0 for k in COUNTERS}
        self.tick_index = 0  # the next tick to run
        self.episode_step = 0
        self.mode = "idle"
        self._obs_stamps: OrderedDict[int, int] = OrderedDict()
        self._episode_seq, self._episode_ns = 0, 0  # first observation seq / wall stamp of the current episode
        self._frames_pending: int | None = None  # the reset's tick, until the frames are from the new episode
        self._teleop: tuple[np.ndarray, float] | None = None  # newest teleop target and its arrival time
        self._raw_target: np.ndarray | None = None  # the newest un-filtered target of the active source
        self._stop_target: np.ndarray | None = None
        self._flags = SafetyFlags()
        self._last_status_mode = ""
        self._log_tick_error, self._log_rejected = RateLimitedLog(log), RateLimitedLog(log)
        self.last_sent: np.ndarray | None = None
        self.extra_counters: Callable[[], dict[str, int]] = dict  # the adapter's own counters, for the status
        self.sync_to_robot()

    # ---- inputs (any thread)
    def submit_chunk(self, chunk: ActionChunk) -> None:
        self.inbox.put_chunk(chunk, self.clock())

    def submit_teleop(self, cmd: JointCommand) -> None:
        self.inbox.put_teleop(cmd, self.clock())

    def submit_takeover(self, event: TakeoverEvent) -> None:
        self.inbox.put_event(event)

    def submit_episode(self, request: dict) -> Future:
        """Queue an episode request (``{"op": "reset", "task":..., "seed":...}`` or ``{"op": "status"}``); it
        runs on the control thread at the next tick and the future resolves to the reply dict."""
        return self.inbox.put_episode(dict(request))

    # ---- the tick (control thread)
    def sync_to_robot(self) -> None:
        """Take the measured configuration as the safe starting command."""
        state = self.robot.read_state()
        self.safety.reset(state.q)
        self.last_sent = self.safety.last_safe.copy()
        self._raw_target = None

    def safe_tick(self) -> None:
        """``tick()`` that logs and counts instead of raising (the loop must survive anything)."""
        try:
            self.tick()
        except Exception as e:
            self.counters["tick_errors"] += 1
            self.tick_index += 1
            self._log_tick_error(logging.ERROR, "tick %d failed: %r", self.tick_index - 1, e, exc_info=True)

    def tick(self) -> None:
        now, k = self.clock(), self.tick_index
        batch = self.inbox.drain()
        self.counters["inputs_superseded"] += batch.superseded
        for req, fut in batch.episode:
            self._episode(req, fut)
        if batch.teleop is not None:  # before the events: a command sent with a request is its preview
            self._teleop_cmd(*batch.teleop)
        for ev in batch.events:
            self._takeover(ev, now)
        if batch.chunk is not None:
            self._chunk(batch.chunk, k)
        target = self._select(k, now)
        cmd, rep = self.safety.filter(target)
        self._flags.clipped |= rep.clipped
        self._flags.rate_limited |= rep.rate_limited
        self._flags.nonfinite_rejected |= rep.nonfinite_rejected
        try:
            self.last_sent = np.asarray(self.robot.send_joint_target(cmd), np.float64)
        except Exception as e:
            self.counters["send_errors"] += 1
            log.warning("send_joint_target failed at tick %d: %r", k, e)
        state = self.robot.read_state()
        self._publish_obs(k, state)
        self.counters["ticks"] += 1
        self.tick_index, self.episode_step = k + 1, self.episode_step + 1
        if self.mode != self._last_status_mode or (k + 1) % self.cfg.status_every == 0:
            self._publish_status(k)

    def _select(self, k: int, now: float) -> np.ndarray:
        """The raw (pre-safety) target for tick k; updates mode, watchdog and flags."""
        fresh = None
        if self.mux.source == "policy":
            fresh = self.executor.action_at(k)
            if fresh is not None:
                self.watchdog.fresh(now)
        elif self._teleop is not None:
            fresh, arrived = self._teleop
            if self.watchdog.last_fresh is None or arrived > self.watchdog.last_fresh:
                self.watchdog.fresh(arrived)
        if fresh is not None:
            self._raw_target = fresh
        state = self.watchdog.state(now)
        prev_mode = self.mode
        if state == "idle":
            self.mode, target = "idle", self.safety.last_safe
        elif state == "ok":
            self.mode = self.mux.source
            target = self._raw_target if self._raw_target is not None else self.safety.last_safe
        elif state == "hold":
            self.mode, target = "hold", self.safety.last_safe
            self._flags.watchdog_hold = True
            self.counters["watchdog_holds"] += prev_mode != "hold"
        else:
            if self._stop_target is None:  # relax to where the robot really is, and stay there
                self._stop_target = self.safety.limits.clip(np.asarray(self.robot.read_state().q, np.float64))
            self.mode, target = "stopped", self._stop_target
            self._flags.safe_stop = True
            self.counters["safe_stops"] += prev_mode != "stopped"
        if state != "stop":
            self._stop_target = None
        if state in ("hold", "stop"):
            self._raw_target = None  # a resumed stream starts from the held command, not an old target
        return target

    # ---- inputs applied on the control thread
    def _chunk(self, chunk: ActionChunk, k: int) -> None:
        self.counters["chunks_received"] += 1
        if chunk.robot_id != self.cfg.robot_id:
            self.counters["wrong_robot"] += 1
            return
        if self.mux.source == "teleop":
            self.counters["chunks_ignored_teleop"] += 1
            return
        if abs(chunk.dt - self.cfg.control_dt) > 0.01 * self.cfg.control_dt:
            self._reject_chunk(chunk, f"dt: {chunk.dt:.5f} s differs from the control period "
                                      f"{self.cfg.control_dt:.5f} s")
            return
        if self._before_episode(chunk):
            self.counters["chunks_pre_reset"] += 1
            self._reject_chunk(chunk, f"computed from observation {chunk.obs_seq}, before the episode reset "
                                      f"(its first observation is {self._episode_seq})")
            return
        res = self.executor.submit(chunk.actions, self._first_tick(chunk, k), k, chunk.header.seq)
        if not res.accepted:
            self._reject_chunk(chunk, res.reason)
            return
        self.counters["chunks_accepted"] += 1
        self.counters["chunk_steps_skipped"] += res.skipped
        self.counters["chunk_steps_blended"] += res.n_overlap

    def _reject_chunk(self, chunk: ActionChunk, reason: str) -> None:
        self.counters["chunks_rejected"] += 1
        self._log_rejected(logging.WARNING, "chunk seq %d from %r rejected: %s", chunk.header.seq,
                           chunk.header.source, reason)

    def _known_obs(self, chunk: ActionChunk) -> bool:
        """Is the chunk's observation one this runtime published recently (seq and stamp match)?"""
        return self._obs_stamps.get(chunk.obs_seq) == chunk.obs_stamp_ns

    def _before_episode(self, chunk: ActionChunk) -> bool:
        """Was the chunk computed from an observation published before the current episode's reset?"""
        if self._known_obs(chunk):
            return chunk.obs_seq < self._episode_seq
        return chunk.obs_stamp_ns < self._episode_ns  # not one of our recent observations: by its stamp

    def _first_tick(self, chunk: ActionChunk, k: int) -> int:
        """The tick the chunk's step 0 was meant for: one after the observation it was computed from."""
        if self._known_obs(chunk):
            return chunk.obs_seq + 1
        # not one of our recent observations (too old, another run): estimate the lateness from its stamp
        self.counters["chunk_obs_unknown"] += 1
        late = max(0, (time.time_ns() - chunk.obs_stamp_ns) // int(round(self.cfg.control_dt * 1e9)))
        return k - int(late)

    def _teleop_cmd(self, cmd: JointCommand, arrived: float) -> None:
        self.counters["teleop_received"] += 1
        if cmd.robot_id != self.cfg.robot_id:
            self.counters["wrong_robot"] += 1
            return
        if self.mux.source != "teleop":
            self.counters["teleop_ignored"] += 1
        self._teleop = (np.asarray(cmd.q_target, np.float64), arrived)  # also the preview for a request

    def _takeover(self, ev: TakeoverEvent, now: float) -> None:
        if ev.robot_id != self.cfg.robot_id:
            self.counters["wrong_robot"] += 1
            return
        if ev.kind == "request":
            preview = None
            if self._teleop is not None and now - self._teleop[1] <= self.cfg.preview_window_s:
                preview = self._teleop[0]
            was = self.mux.holder
            d = self.mux.request(ev.operator_id, self.safety.last_safe, preview)
            if d.kind == "engaged" and was is None:
                self.executor.clear()  # the policy's plan is void once the operator holds the robot
                self._raw_target, self._teleop = None, None
                self.watchdog.fresh(now)
            self._decided(d)
        elif ev.kind == "released":
            d = self.mux.release(ev.operator_id)
            if d is None:
                self.counters["takeover_ignored"] += 1
                return
            self._raw_target, self._teleop = None, None
            self.watchdog.fresh(now)  # the policy has hold_after_s to resume, then hold / safe stop
            self.counters["takeover_released"] += 1
        else:  # engaged / rejected are decisions (ours, echoed back by the bus): nothing to do
            self.counters["takeover_ignored"] += 1

    def _decided(self, d: TakeoverDecision) -> None:
        self.counters["takeover_" + d.kind] += 1
        log.info("takeover %s for operator %r%s", d.kind, d.operator_id, f": {d.reason}" if d.reason else "")
        self.sink.takeover(TakeoverEvent.create(seq=self.counters["takeover_" + d.kind], source=self.cfg.source,
                                                robot_id=self.cfg.robot_id, kind=d.kind, reason=d.reason,
                                                operator_id=d.operator_id))

    # ---- episodes (control thread; other threads go through ``submit_episode``)
    def _episode(self, req: dict, fut: Future) -> None:
        try:
            r = parse_request(req)
            reply = {"ok": True, **({"reset": self.reset_episode(r.task, r.seed)} if r.op == "reset" else {}),
                     **self.episode_status()}
        except Exception as e:
            fut.set_exception(e)
        else:
            fut.set_result(reply)

    def reset_episode(self, task: str | None = None, seed: int | None = None) -> dict:
        """Reset the robot's episode, release a takeover, drop the plan and restart the step count; the
        backend's episode info. RuntimeError for a robot that is not a ``shared.hal.EpisodicRobot``."""
        if not isinstance(self.robot, EpisodicRobot):
            raise RuntimeError(f"{type(self.robot).__name__} is not episodic (not a shared.hal.EpisodicRobot): "
                               "it cannot reset")
        info = self.robot.reset(task=task, seed=seed)
        d = self.mux.force_release("episode reset")
        if d is not None:
            self._decided(d)
        self.executor.clear()
        self.watchdog.forget()
        self._teleop = None
        self.sync_to_robot()
        self.episode_step, self.mode = 0, "idle"
        self._episode_seq, self._episode_ns = self.tick_index, time.time_ns()  # this tick's observation is the first
        if self.on_reset is not None:
            self.on_reset()
            self._frames_pending = self.tick_index
        self.counters["episode_resets"] += 1
        return plain(info or {})

    def episode_status(self) -> dict:
        """The task status (episodic robots only), the instruction, the tick, the episode step and the mode."""
        out = {**plain(self.robot.task_status()), "diagnostics": plain(self.robot.task_diagnostics())} \
            if isinstance(self.robot, EpisodicRobot) else {}
        return {**out, "instruction": self.instruction, "tick": self.tick_index, "step": self.episode_step,
                "mode": self.mode}

    @property
    def instruction(self) -> str:
        return str(self.robot.instruction or "") if isinstance(self.robot, EpisodicRobot) else ""

    # ---- outputs
    def _publish_obs(self, k: int, state) -> None:
        sent = self.last_sent if self.last_sent is not None else state.last_command
        images = self.frames()
        if self._frames_pending is not None:
            if not images and k - self._frames_pending < self.cfg.reset_frames_wait:
                self.counters["obs_held_for_frames"] += 1  # until the grabber rendered the new scene
                return
            if not images:
                log.warning("no camera frames %d ticks after the episode reset: publishing without images",
                            self.cfg.reset_frames_wait)
            self._frames_pending = None
        msg = Observation.create(
            seq=k, source=self.cfg.source, robot_id=self.cfg.robot_id, step=self.episode_step,
            q=np.asarray(state.q, np.float32), dq=np.asarray(state.dq, np.float32),
            last_command=np.asarray(sent, np.float32), images=images,
            instruction=self.instruction[:1024], mode=self.mode)
        self._obs_stamps[k] = msg.header.stamp_ns
        while len(self._obs_stamps) > self.cfg.obs_history:
            self._obs_stamps.popitem(last=False)
        self.sink.observation(msg)

    def _publish_status(self, k: int) -> None:
        counters = dict(self.counters)
        counters.update({f"safety_{n}": v for n, v in self.safety.counters.items()})
        counters.update(self.extra_counters())
        msg = RobotStatus.create(seq=k, source=self.cfg.source, robot_id=self.cfg.robot_id, mode=self.mode,
                                 tick=k, active_chunk_seq=self.executor.active_seq, safety=self._flags,
                                 counters={n: int(v) for n, v in counters.items()})
        self._flags, self._last_status_mode = SafetyFlags(), self.mode
        self.sink.status(msg)
