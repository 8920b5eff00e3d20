"""Evaluation through the real services: a zenoh router, ``services.robot_sim`` (MuJoCo, the policy's cameras at
its resolution, the chosen object set) and ``services.inference --checkpoint`` as OS processes on a loopback port
of their own; episodes are driven over robot_sim's episode queryable (``{prefix}/robot/{id}/episode``, see
``robot_runtime.episode``) exactly as an operator would.

Readiness is waited for, never slept for: the router's and robot_sim's READY lines, the inference service's
liveliness token, then the policy driving the robot (a status with mode "policy"). Each episode: ``reset`` (task,
seed), then ``status`` polled until success or the step budget; the score counts the subtasks latched by the
budget's step (``done_step``), so a poll landing a few ticks late does not change it. Wall-clock time runs: the
robot ticks at 30 Hz whatever the model costs (a slow model answers late and the executor skips what is past), so
unlike lock-step the result depends on the machine and is not bit-reproducible.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from shared.bus import BusSettings, alive_services, open_session, request
from shared.keys import Keys
from services.inference.settings import InferenceSettings
from services.robot_sim.tasks import task_names
from services.robot_sim.tasks.object_sets import check_object_set
from training.processes import Service, free_port, wait_for
from training.eval.journal import EvalJournal, checkpoint_sha256, eval_key, options_settings
from training.eval.report import check_workers, episode_record, run_seeds, run_seeds_out_of_order, summary
from training.policy.checkpoint import read_metadata
from training.policy.config import PolicyConfig
from training.policy.model import check_noise_scale

ROBOT_ID = "eval0"
INSTANCE = "eval"
_INFER = InferenceSettings.model_fields


@dataclass(frozen=True)
class ServicesOptions:
    cadence: Literal["asap", "every_k"] = _INFER["cadence"].default
    every_k: int = _INFER["every_k"].default
    max_steps: int | None = None  # None: the task's episode budget
    device: str = "auto"
    torch_threads: int = 1
    noise_scale: float = _INFER["noise_scale"].default  # the inference service's --noise-scale
    camera_hz: float = 30.0
    startup_timeout_s: float = 180.0

    def __post_init__(self):
        if self.cadence not in ("asap", "every_k"):
            raise ValueError(f"cadence: unknown {self.cadence!r}; valid: asap, every_k")
        if self.max_steps is not None and (isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int)
                                           or self.max_steps < 1):
            raise ValueError(f"max_steps: must be a positive integer or None, got {self.max_steps!r}")
        check_noise_scale(self.noise_scale)


def policy_config(checkpoint: str | Path) -> tuple[PolicyConfig, str]:
    """The checkpoint's policy config and policy id (header only, as the inference service names it); ValueError
    naming the field when it is not a policy checkpoint."""
    path = Path(checkpoint)
    if not path.is_file():
        raise ValueError(f"checkpoint: {path} does not exist")
    try:
        meta = read_metadata(path)
        config = PolicyConfig.from_json(meta["config"])
        extra = json.loads(meta.get("extra", "{}"))
    except (KeyError, ValueError, TypeError) as e:
        raise ValueError(f"checkpoint: {path} is not a policy checkpoint ({e})") from None
    return config, str(extra.get("policy_id") or f"{config.name}:{path.name}")


def score_by(status: dict, max_steps: int) -> dict:
    """The status as it stood at step ``max_steps``: subtasks latched after it do not count."""
    done = {k: bool(v) and status.get("done_step", {}).get(k, 0) <= max_steps for k, v in status["subtasks"].items()}
    points = status.get("points", {})
    return {"score": sum(int(points.get(k, 0)) for k, v in done.items() if v), "success": all(done.values()),
            "subtasks": done, "diagnostics": status.get("diagnostics", {}),  # the scene when the wait ended
            "done_step": {k: v for k, v in status.get("done_step", {}).items() if done.get(k)}}


def drive_episode(session, keys: Keys, robot_id: str, task: str, seed: int, *, max_steps: int | None = None,
                  alive=()) -> dict:
    """One episode over a running robot's episode queryable: ``reset`` (task, seed), then ``status`` polled until
    success or the step budget; the episode record (score by the budget's step, success, steps, wall time).
    ``alive``: services whose death ends the wait with an error naming them."""
    t0 = time.perf_counter()
    key = keys.robot_episode(robot_id)
    rep = request(session, key, {"op": "reset", "task": task, "seed": int(seed)}, timeout=30.0)
    budget = max_steps or int(rep["reset"]["max_steps"])

    def ended() -> dict | None:
        st = request(session, key, {"op": "status"}, timeout=10.0)
        return st if st["success"] or st["step"] >= budget else None

    status = wait_for(ended, budget * 0.2 + 60.0, f"episode seed {seed} to end", alive=alive)
    final = score_by(status, budget)
    steps = max(status.get("done_step", {}).values(), default=0) if final["success"] else budget
    return episode_record(seed, final, min(steps, int(status["step"])), time.perf_counter() - t0)


class ServicesEvaluator:
    """``with ServicesEvaluator(ckpt, "open_box") as ev: ev.run(seeds)`` -- starts the stack on enter."""

    def __init__(self, checkpoint: str | Path, task: str = "open_box", *, objects: str = "seen",
                 options: ServicesOptions = ServicesOptions()):
        if task not in task_names():
            raise ValueError(f"task: unknown {task!r}; valid: {', '.join(task_names())}")
        self.task, self.objects, self.options = task, check_object_set(objects), options
        self.checkpoint = str(checkpoint)
        self.config, self.policy_id = policy_config(checkpoint)
        self.services: list[Service] = []
        self.exit_codes: dict[str, int] = {}  # of the stopped services (0: a clean SIGTERM shutdown)
        self.session = None
        self.keys = Keys()

    # ---- the stack
    def start(self) -> None:
        o, port = self.options, free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        env = {"EW2D_ZENOH_MODE": "client", "EW2D_ZENOH_CONNECT": endpoint, "EW2D_ZENOH_MULTICAST": "false"}
        h, w = self.config.camera_hw
        try:
            router = Service("shared.bus", "--listen", endpoint, name="router")
            self.services.append(router)
            router.wait_line("READY", o.startup_timeout_s)
            robot = Service("services.robot_sim", "--robot-id", ROBOT_ID, "--task", self.task,
                            "--objects", self.objects, "--image-height", str(h), "--image-width", str(w),
                            "--cameras", ",".join(self.config.cameras), "--camera-hz", str(o.camera_hz),
                            "--no-http", env=env, name="robot_sim")
            infer = Service("services.inference", "--checkpoint", self.checkpoint, "--no-http",
                            "--instance", INSTANCE, "--cadence", o.cadence, "--every-k", str(o.every_k),
                            "--device", o.device, "--torch-threads", str(o.torch_threads),
                            "--noise-scale", str(o.noise_scale), env=env,
                            name="inference")
            self.services += [robot, infer]
            robot.wait_line("READY", o.startup_timeout_s)
            infer.wait_line("READY", o.startup_timeout_s)
            self.session = open_session(BusSettings(mode="client", connect=[endpoint], multicast=False))
            wait_for(lambda: ("inference", INSTANCE) in alive_services(self.session, self.keys), o.startup_timeout_s,
                     "the inference service on the bus", alive=self.services)
            wait_for(lambda: self._status().get("mode") == "policy", o.startup_timeout_s,
                     "the policy driving the robot", alive=self.services)
        except BaseException:
            self.close()
            raise

    def _status(self) -> dict:
        return request(self.session, self.keys.robot_episode(ROBOT_ID), {"op": "status"}, timeout=10.0)

    # ---- episodes
    def episode(self, seed: int) -> dict:
        return drive_episode(self.session, self.keys, ROBOT_ID, self.task, seed, max_steps=self.options.max_steps,
                             alive=self.services)

    def settings(self, stacks: int = 1) -> dict:
        """The evaluation's settings (the journal key); ``parallel_stacks`` only when several stacks shared the
        machine -- in a wall-clock loop that changes the timing, so their episodes are kept apart."""
        extra = {"parallel_stacks": stacks} if stacks > 1 else {}
        return {**options_settings(self.options), "cameras": list(self.config.cameras),
                "image_hw": list(self.config.camera_hw), **extra}

    def run(self, seeds: list[int], progress=None, journal_dir: str | Path | None = None, workers: int = 1) -> dict:
        """Every seed in order; the report tagged ``"evaluator": "services"``. ``progress(k, n, record)`` after each
        episode; ``journal_dir`` as ``LockstepEvaluator.run`` (a wall-clock loop: a reused episode is the one
        measured before, not a re-measurement). ``workers > 1`` starts that many stacks in all (this one and
        more, each on its own port) and drives them from threads, one episode per stack at a time."""
        check_workers(workers)
        t0 = time.perf_counter()
        sha = checkpoint_sha256(self.checkpoint)
        journal = None
        if journal_dir is not None:
            journal = EvalJournal(journal_dir, eval_key("services", self.task, self.objects, sha, self.policy_id,
                                                        self.settings(workers)))
        if workers > 1:
            episodes = self._run_stacks(list(seeds), progress, journal, workers)
        else:
            episodes = run_seeds(self.episode, seeds, progress, journal)
        return summary("services", episodes, task=self.task, objects=self.objects, checkpoint=self.checkpoint,
                       policy_id=self.policy_id, settings=self.settings(workers),
                       wall_s=time.perf_counter() - t0, checkpoint_sha256=sha)

    def _run_stacks(self, seeds: list[int], progress, journal, workers: int) -> list[dict]:
        """The seeds the journal lacks over this stack and up to ``workers - 1`` more, then all in seed order."""
        return run_seeds_out_of_order(seeds, progress, journal,
                                      lambda todo, on_record: self._drive_stacks(todo, on_record, workers))

    def _drive_stacks(self, todo: list[int], on_record, workers: int) -> None:
        """Start the extra stacks, drive every stack from its own thread (one episode at a time) until ``todo`` is
        empty; the first error stops the others and is raised here."""
        todo, lock, errors, stacks = list(todo), threading.Lock(), [], [self]
        try:
            for _ in range(min(workers, len(todo)) - 1):
                other = ServicesEvaluator(self.checkpoint, self.task, objects=self.objects, options=self.options)
                stacks.append(other)
                other.start()

            def drive(ev: "ServicesEvaluator") -> None:
                while True:
                    with lock:
                        if not todo or errors:
                            return
                        seed = todo.pop(0)
                    try:
                        on_record(ev.episode(seed))
                    except BaseException as e:  # noqa: BLE001 -- re-raised in the caller's thread
                        with lock:
                            errors.append(e)
                        return

            threads = [threading.Thread(target=drive, args=(ev,), name=f"eval-stack-{i}", daemon=True)
                       for i, ev in enumerate(stacks)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        finally:
            for other in stacks[1:]:
                other.close()
        if errors:
            raise errors[0]

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None
        for s in reversed(self.services):
            self.exit_codes[s.name] = s.stop()
        self.services = []

    def __enter__(self) -> "ServicesEvaluator":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def evaluate_services(checkpoint: str | Path, task: str, seeds: list[int], *, objects: str = "seen",
                      options: ServicesOptions = ServicesOptions(), progress=None,
                      journal_dir: str | Path | None = None, workers: int = 1) -> dict:
    """The services evaluation of ``checkpoint`` on ``task`` over ``seeds``; the report (resumable with
    ``journal_dir``; ``workers`` stacks side by side)."""
    with ServicesEvaluator(checkpoint, task, objects=objects, options=options) as ev:
        return ev.run(list(seeds), progress, journal_dir, workers)
