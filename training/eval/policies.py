"""What an evaluator can evaluate, as the inference service's ``Policy`` (``infer(obs) -> ActionChunk``, ``reset()``,
``metadata``): a checkpoint, a ``PolicyModel``, any ``Policy``, a plain callable ``batch -> (H, 24) chunk``, or the
scripted expert (``EXPERT``), so all of them run through the same runtime.

* a checkpoint path or a ``PolicyModel`` becomes ``services.inference.policy.LocalModelPolicy`` -- the class the
  inference service serves, with its observation checks, ``observation_batch`` conversion (decode, resize with
  ``training.policy.encoders.resize_image``), per-observation noise seed and clipping;
* a callable gets the very batch ``observation_batch`` builds for the model (``images`` / ``q`` / ``instruction``)
  and returns the chunk in robot units (``BatchPolicy``);
* ``ExpertPolicy`` answers each observation with the scripted expert's next ``horizon`` commands (privileged: it
  reads the simulator's scene, so it needs the evaluator's robot).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from shared.action_layout import ACTION_DIM, HORIZON
from shared.messages import ActionChunk, Observation
from services.inference.policy import LOWER32, UPPER32, LocalModelPolicy, Policy, chunk_for, observation_batch
from services.robot_sim.expert import Expert
from services.robot_sim.mujoco_robot import MujocoRobot
from training.policy import PolicyModel

EXPERT = "expert"  # the policy spec of the scripted expert
EXPERT_POLICY_ID = "scripted_expert"  # its reports' policy_id
PolicySpec = str | Path | PolicyModel | Policy | Callable[[dict], Any]


class BatchPolicy:
    """A callable ``batch -> (H, 24)`` chunk (numpy or torch, optionally with a leading batch dim of 1) as a
    Policy; ``cameras`` / ``camera_hw`` / ``input_hw`` say what its batch holds (as a PolicyConfig would)."""

    def __init__(self, fn: Callable[[dict], Any], *, cameras: tuple[str, ...] = ("top", "wrist_left", "wrist_right"),
                 camera_hw: tuple[int, int] = (240, 320), input_hw: tuple[int, int] = (96, 128),
                 policy_id: str = "callable"):
        self.fn, self.input_hw = fn, tuple(input_hw)
        self.metadata: dict[str, Any] = {"policy_id": policy_id, "trained": False, "checkpoint": None,
                                         "cameras": list(cameras), "camera_hw": list(camera_hw),
                                         "horizon": HORIZON}

    def infer(self, obs: Observation) -> ActionChunk:
        batch = observation_batch(obs, tuple(self.metadata["cameras"]), self.input_hw)
        out = self.fn(batch)
        out = out.detach().float().cpu().numpy() if isinstance(out, torch.Tensor) else np.asarray(out, np.float32)
        if out.ndim == 3 and out.shape[0] == 1:
            out = out[0]
        if out.ndim != 2 or out.shape[1] != ACTION_DIM or out.shape[0] < 1:
            raise ValueError(f"actions: the policy callable must return (H, {ACTION_DIM}), got {out.shape}")
        return chunk_for(obs, out.astype(np.float32), self.metadata["policy_id"])

    def reset(self) -> None:
        """Stateless."""


class ExpertPolicy:
    """The scripted expert as a chunking policy. The expert is stepped once per control tick of the episode (its
    plan's clock is the episode step); for an observation at step s it is caught up to s, and a copy of it plays
    the next ``horizon`` commands (ticks s+1 .. s+H) on the scene as it is now."""

    def __init__(self, robot: MujocoRobot, horizon: int = HORIZON):
        self.robot, self.horizon = robot, int(horizon)
        self.metadata: dict[str, Any] = {"policy_id": EXPERT_POLICY_ID, "trained": False, "checkpoint": None,
                                         "cameras": [], "camera_hw": list(robot.config.image_hw), "horizon": horizon}
        self._expert: Expert | None = None
        self._done = 0  # commands the expert has produced (for ticks 1 .. done of the episode)

    def reset(self) -> None:
        """A new episode (after the robot's reset): a fresh expert planning on the new scene."""
        self._expert, self._done = None, 0

    def infer(self, obs: Observation) -> ActionChunk:
        if self._expert is None:
            self._expert = Expert(self.robot)
        ex = self._expert
        while self._done < obs.step:  # the ticks since the last chunk
            ex.act()
            self._done += 1
        ahead = copy.deepcopy(ex, memo={id(ex.robot): ex.robot, id(ex.kin): ex.kin})
        actions = np.clip(np.array([ahead.act() for _ in range(self.horizon)], np.float32), LOWER32, UPPER32)
        return chunk_for(obs, actions, self.metadata["policy_id"])


def make_policy(spec: PolicySpec, robot: MujocoRobot | None = None, *, device: str = "auto",
                seed: int = 0, noise_scale: float = 1.0) -> Policy:
    """The Policy for ``spec`` (see the module docstring); ``robot`` is needed by the expert only; ``noise_scale``
    applies to a checkpoint or a PolicyModel (``LocalModelPolicy``)."""
    if isinstance(spec, str) and spec == EXPERT:
        if robot is None:
            raise ValueError("policy: the scripted expert needs the evaluator's robot")
        return ExpertPolicy(robot)
    if isinstance(spec, (str, Path)):
        return LocalModelPolicy.from_checkpoint(spec, device=device, seed=seed, noise_scale=noise_scale)
    if isinstance(spec, PolicyModel):
        return LocalModelPolicy(spec, policy_id=f"{spec.config.name}-in-process", trained=False, seed=seed,
                                noise_scale=noise_scale)
    if isinstance(spec, Policy):
        return spec
    if callable(spec):
        return BatchPolicy(spec)
    raise TypeError(f"policy: expected a checkpoint path, a PolicyModel, a Policy, a callable or {EXPERT!r}, "
                    f"got {type(spec).__name__}")


def policy_view(policy: Policy) -> tuple[tuple[str, ...], tuple[int, int]]:
    """(cameras, camera_hw) the policy's observations must carry (from its metadata)."""
    md = policy.metadata
    return tuple(md.get("cameras") or ()), tuple(md.get("camera_hw") or (240, 320))
