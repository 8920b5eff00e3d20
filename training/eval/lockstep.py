"""Lock-step evaluation in one process: the robot_sim service's runtime over a MujocoRobot, ticked in simulated time.

Each tick is ``RobotRuntime.tick()`` -- the code the robot_sim service runs at 30 Hz (inbox, ChunkExecutor with
the overlap blending of paper eq. (19), Appendix A, the source mux, the safety layer, the watchdog) with its
service defaults (``RobotSimSettings().runtime_config()``). The observation it publishes goes through the bus
codec (JPEG at the service's quality by default) and the inference service's ``PolicyHost`` / ``Policy``
(``LocalModelPolicy``: ``observation_batch`` with ``resize_image``, per-observation noise, clipping); the chunk is
re-stamped as the Zenoh node stamps it and submitted to the runtime as an ActionChunk.

Time is simulated: the runtime's clock is the tick count times the control period and physics only advances in
``tick()``, so **the policy's compute does not count against the control period** -- however slow the model, the
robot waits for it. Latency is modelled instead: a chunk computed from the observation of tick k is submitted
before tick ``k + 1 + latency_ticks`` (0: in time for the next tick; the executor skips the steps that are already
past, as on the real robot). Cadence as the Zenoh node's: ``asap`` serves the newest observation once the worker
is free -- an inference occupies it for ``max(1, latency_ticks)`` ticks -- and ``every_k`` serves it once its
step is at least k past the last served one. Images are rendered from the state of the tick they are published
at (the service renders on a grabber thread at ``--camera-hz``, so its frames can be up to a tick older).

Besides the task's end-state diagnostics each record carries ``arm_blocked_s``: the longest stretch an arm was
held short of its command (the palm at the commanded joints more than the DAgger detector's ``blocked_m`` from
the palm at the measured ones, ``training.dagger.scene.robot_arm_gap``) -- on open_box, a hand resting on the
box's rim.

For a fixed seed list, task, object set and policy the results are identical run to run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from robot_runtime import RobotRuntime, RuntimeConfig
from shared import codec
from shared.messages import ActionChunk, Observation, RobotStatus, TakeoverEvent
from services.inference.host import PolicyHost
from services.inference.settings import InferenceSettings
from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.settings import RobotSimSettings
from services.robot_sim.tasks import task_names
from services.robot_sim.tasks.object_sets import check_object_set
from training.dagger.detector import DetectorConfig
from training.dagger.scene import robot_arm_gap
from training.eval.journal import EvalJournal, checkpoint_sha256, eval_key, options_settings
from training.eval.policies import EXPERT, PolicySpec, make_policy, policy_view
from training.eval.report import check_workers, episode_record, run_seeds, run_seeds_out_of_order, summary
from training.eval.workers import run_parallel, worker_config
from training.policy.model import check_noise_scale

_INFER = InferenceSettings.model_fields
_ROBOT = RobotSimSettings.model_fields
SERVE_MODES = tuple(_INFER["serve_modes"].default_factory())  # the robot modes the inference service answers


@dataclass(frozen=True)
class LockstepOptions:
    """How the loop runs; defaults are the inference / robot_sim services' defaults where they have one."""

    cadence: Literal["asap", "every_k"] = _INFER["cadence"].default
    every_k: int = _INFER["every_k"].default
    latency_ticks: int = 1  # the chunk of tick k's observation is submitted before tick k + 1 + latency_ticks
    max_steps: int | None = None  # None: the task's episode budget
    image_format: Literal["jpeg", "png", "raw"] = _ROBOT["image_format"].default
    jpeg_quality: int = _ROBOT["jpeg_quality"].default
    noise_scale: float = _INFER["noise_scale"].default  # the policy's start noise x this (1: as trained)

    def __post_init__(self):
        if self.cadence not in ("asap", "every_k"):
            raise ValueError(f"cadence: unknown {self.cadence!r}; valid: asap, every_k")
        for name, low in (("every_k", 1), ("latency_ticks", 0), ("jpeg_quality", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"{name}: must be an integer >= {low}, got {v!r}")
        if self.max_steps is not None and (isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int)
                                           or self.max_steps < 1):
            raise ValueError(f"max_steps: must be a positive integer or None, got {self.max_steps!r}")
        if self.image_format not in ("jpeg", "png", "raw"):
            raise ValueError(f"image_format: unknown {self.image_format!r}; valid: jpeg, png, raw")
        check_noise_scale(self.noise_scale)


class _LastObservation:
    """The runtime's sink: keeps the newest observation (status and takeover messages are not needed here)."""

    def __init__(self) -> None:
        self.obs: Observation | None = None

    def observation(self, msg: Observation) -> None:
        self.obs = msg

    def status(self, msg: RobotStatus) -> None:
        pass

    def takeover(self, msg: TakeoverEvent) -> None:
        pass


class LockstepEvaluator:
    """``LockstepEvaluator(policy, "open_box").run([100000, 100001])`` -> the report (``training.eval.report``).

    ``policy``: a checkpoint path, a PolicyModel, a ``services.inference.policy.Policy``, a callable
    ``batch -> (H, 24)`` or ``training.eval.policies.EXPERT``. The robot renders the policy's cameras at its
    ``camera_hw`` (none for the expert). Use with ``with`` (the robot's renderer is released on exit).
    """

    def __init__(self, policy: PolicySpec, task: str = "open_box", *, objects: str = "seen",
                 options: LockstepOptions = LockstepOptions(), device: str = "auto", noise_seed: int = 0,
                 runtime: RuntimeConfig | None = None):
        if task not in task_names():
            raise ValueError(f"task: unknown {task!r}; valid: {', '.join(task_names())}")
        self.task, self.objects, self.options = task, check_object_set(objects), options
        expert = isinstance(policy, str) and policy == EXPERT
        resolved = None if expert else make_policy(policy, device=device, seed=noise_seed,
                                                   noise_scale=options.noise_scale)
        cameras, hw = policy_view(resolved) if resolved is not None else ((), (48, 64))
        self.checkpoint = str(policy) if isinstance(policy, (str, Path)) and not expert else None
        self.expert = expert
        self._device, self._noise_seed, self._custom_runtime = device, noise_seed, runtime is not None
        self.cameras = cameras
        self.robot = MujocoRobot(SimConfig(task=task, objects=objects, image_hw=hw, render=bool(cameras),
                                           cameras=cameras or ("top",)))
        self.robot.connect()
        self.policy = resolved if resolved is not None else make_policy(EXPERT, self.robot)
        self.host = PolicyHost(self.policy, instance="lockstep")
        self.cfg = runtime or RobotSimSettings.model_construct().runtime_config()
        self._now, self._render = 0.0, False
        self.sink = _LastObservation()
        self.runtime = RobotRuntime(self.robot, self.cfg, self.sink, frames=self._frames, clock=lambda: self._now)
        self.chunks = 0

    def _frames(self) -> dict[str, np.ndarray]:
        return self.robot.render(self.cameras) if self._render else {}

    def _wire(self, obs: Observation) -> Observation:
        """The observation as the inference service receives it (encoded and decoded by the bus codec)."""
        o = self.options
        if o.image_format == "raw":
            return obs
        return codec.decode(codec.encode(obs, o.image_format, o.jpeg_quality), Observation)

    def _infer(self, obs: Observation) -> ActionChunk:
        chunk, _ = self.host.act(self._wire(obs), "lockstep")
        self.chunks += 1
        return chunk.model_copy(update={"header": ActionChunk.header_for(seq=self.chunks, source="inference/lockstep")})

    def _due(self, step: int, last_step: int | None) -> bool:
        o = self.options
        return o.cadence == "asap" or last_step is None or not 0 <= step - last_step < o.every_k

    def episode(self, seed: int) -> dict:
        """One seeded episode until success or the step budget; its record (``report.episode_record``)."""
        t0 = time.perf_counter()
        rt, o, dt = self.runtime, self.options, self.cfg.control_dt
        info = rt.reset_episode(self.task, int(seed))  # what the episode request's reset runs
        self.policy.reset()
        max_steps = o.max_steps or int(info["max_steps"])
        pending: list[tuple[int, ActionChunk]] = []  # (submit before this tick, chunk)
        free_at, last_step = rt.tick_index, None
        blocked, longest, blocked_m = 0, 0, DetectorConfig().blocked_m  # ticks an arm is short of its command
        while rt.episode_step < max_steps:
            k = rt.tick_index
            for item in [p for p in pending if p[0] <= k]:
                pending.remove(item)
                rt.submit_chunk(item[1])
            serve = k >= free_at and self._due(rt.episode_step, last_step)
            self._now, self._render = k * dt, serve and bool(self.cameras)
            rt.tick()
            obs = self.sink.obs
            if serve and obs.mode in SERVE_MODES:
                pending.append((k + 1 + o.latency_ticks, self._infer(obs)))
                free_at, last_step = k + max(1, o.latency_ticks), obs.step
            blocked = blocked + 1 if robot_arm_gap(self.robot) > blocked_m else 0
            longest = max(longest, blocked)
            if self.robot.task_status()["success"]:
                break
        status = {**self.robot.task_status(),
                  "diagnostics": {**self.robot.task_diagnostics(), "arm_blocked_s": round(longest * dt, 4)}}
        return episode_record(seed, status, status["step"], time.perf_counter() - t0)

    def settings(self) -> dict:
        """What the episodes depend on besides the checkpoint and the seed (the journal's reuse key)."""
        return {**options_settings(self.options), "cameras": list(self.cameras),
                "image_hw": list(self.robot.config.image_hw)}

    def run(self, seeds: list[int], progress=None, journal_dir: str | Path | None = None, workers: int = 1) -> dict:
        """Every seed in order; the report tagged ``"evaluator": "lockstep"``. ``progress(k, n, record)`` after each
        episode. With ``journal_dir`` the episodes already in its journal for this checkpoint and these settings
        are reused and new ones appended (``training.eval.journal``). ``workers > 1`` runs the episodes in that
        many worker processes (``training.eval.workers``; the same results, a checkpoint file or the expert)."""
        check_workers(workers)
        if workers > 1 and ((self.checkpoint is None and not self.expert) or self._custom_runtime):
            raise ValueError("workers: parallel workers load the policy from a checkpoint file (or run the expert) "
                             "with the service's runtime; this evaluator has an in-memory policy or a custom runtime")
        t0 = time.perf_counter()
        sha, policy_id = checkpoint_sha256(self.checkpoint), str(self.policy.metadata.get("policy_id", ""))
        journal = None
        if journal_dir is not None:
            if sha is None and not self.expert:
                raise ValueError("journal_dir: only a checkpoint file (identified by its sha256) or the scripted "
                                 "expert can be journalled, not an in-memory policy")
            journal = EvalJournal(journal_dir, eval_key("lockstep", self.task, self.objects, sha, policy_id,
                                                        self.settings()))
        if workers > 1:
            episodes = self._run_parallel(list(seeds), progress, journal, workers)
        else:
            episodes = run_seeds(self.episode, seeds, progress, journal)
        return summary("lockstep", episodes, task=self.task, objects=self.objects, checkpoint=self.checkpoint,
                       policy_id=policy_id, settings=self.settings(), wall_s=time.perf_counter() - t0,
                       checkpoint_sha256=sha)

    def _run_parallel(self, seeds: list[int], progress, journal, workers: int) -> list[dict]:
        """The seeds the journal lacks over worker processes (journalled as they finish), then all in seed order."""
        import torch  # noqa: PLC0415 -- the policy has loaded it already

        config = worker_config(EXPERT if self.expert else self.checkpoint, self.task, self.objects, self.options,
                               self._device, torch.get_num_threads(), self._noise_seed)
        return run_seeds_out_of_order(seeds, progress, journal,
                                      lambda todo, on_record: run_parallel(config, todo, workers, on_record))

    def close(self) -> None:
        self.robot.close()

    def __enter__(self) -> "LockstepEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def evaluate_lockstep(policy: PolicySpec, task: str, seeds: list[int], *, objects: str = "seen",
                      options: LockstepOptions = LockstepOptions(), device: str = "auto", progress=None,
                      journal_dir: str | Path | None = None, workers: int = 1) -> dict:
    """Lock-step evaluation of ``policy`` on ``task`` over ``seeds``; the report (resumable with ``journal_dir``,
    parallel over ``workers`` processes)."""
    with LockstepEvaluator(policy, task, objects=objects, options=options, device=device) as ev:
        return ev.run(list(seeds), progress, journal_dir, workers)
