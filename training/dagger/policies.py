"""What may drive a DAgger rollout: anything with ``infer(Observation) -> ActionChunk`` (a ``services.inference``
Policy), a ``PolicyModel``, a checkpoint path, or a plain callable ``obs -> (T, 24)`` actions; and two
deliberately bad policies for tests and measurements (``hold_policy``, ``drift_policy``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from services.inference.policy import LocalModelPolicy
from shared import action_layout as al
from shared.messages import ActionChunk, Observation
from training.policy import PolicyModel

ChunkFn = Callable[[Observation], ActionChunk]


def as_chunk_fn(policy: Any, *, device: str = "auto", seed: int = 0) -> tuple[ChunkFn, str]:
    """(obs -> ActionChunk, a policy id) for any of the accepted kinds."""
    if isinstance(policy, (str, Path)):
        policy = LocalModelPolicy.from_checkpoint(policy, device=device, seed=seed)
    elif isinstance(policy, PolicyModel):
        policy = LocalModelPolicy(policy, policy_id=f"{policy.config.name}-in-process", trained=True, seed=seed)
    if hasattr(policy, "infer"):
        return policy.infer, str(getattr(policy, "metadata", {}).get("policy_id", type(policy).__name__))
    if not callable(policy):
        raise TypeError(f"policy: expected a Policy (infer), a PolicyModel, a checkpoint path or a callable, "
                        f"got {type(policy).__name__}")

    def infer(obs: Observation) -> ActionChunk:
        out = policy(obs)
        if isinstance(out, ActionChunk):
            return out
        a = np.asarray(out, np.float32)
        if a.ndim != 2 or a.shape[1] != al.ACTION_DIM or not np.isfinite(a).all():
            raise ValueError(f"policy: expected finite (T, {al.ACTION_DIM}) actions, got shape {a.shape}")
        return ActionChunk.create(source="dagger-callable", robot_id=obs.robot_id, obs_seq=obs.header.seq,
                                  obs_stamp_ns=obs.header.stamp_ns, actions=al.clip(a).astype(np.float32),
                                  dt=al.CONTROL_DT)

    return infer, str(getattr(policy, "__name__", type(policy).__name__))


def hold_policy(obs: Observation) -> np.ndarray:
    """Holds the robot where it is commanded (a policy that never makes progress)."""
    return np.repeat(np.asarray(obs.last_command, np.float32)[None], al.HORIZON, 0)


def drift_policy(rate: float = 0.15, seed: int = 0) -> Callable[[Observation], np.ndarray]:
    """Moves every arm joint at ``rate`` x its speed limit in a fixed random direction and slowly closes the hands:
    a policy that wanders off (a bounded drift: it stops at the joint limits)."""
    direction = np.random.default_rng(seed).choice([-1.0, 1.0], al.ACTION_DIM)
    speed = rate * al.MAX_RATE * al.CONTROL_DT * direction
    steps = np.arange(1, al.HORIZON + 1, dtype=np.float64)[:, None]

    def drift(obs: Observation) -> np.ndarray:
        return al.clip(np.asarray(obs.last_command, np.float64)[None] + steps * speed).astype(np.float32)

    drift.__name__ = f"drift_policy(rate={rate}, seed={seed})"
    return drift
