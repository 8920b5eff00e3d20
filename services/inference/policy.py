"""The Policy interface the server serves, and its local-model implementation.

A Policy is three things: ``infer(observation) -> ActionChunk``, ``reset()``, and a ``metadata`` dict. Anything
with them plugs into the server (a local model, a remote client, a recorder, a scripted expert in tests).

``LocalModelPolicy`` runs a ``training.policy.PolicyModel``. Its noise is seeded per observation: the generator
seed is a hash of (base seed, robot_id, step, q, dq, last_command, instruction), so a fixed seed gives
reproducible chunks and the same observation gets the same chunk whichever transport it came through.
"""

from __future__ import annotations

import hashlib
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from shared.action_layout import ACTION_DIM, CONTROL_DT, LOWER, NAMES, UPPER
from shared.errors import DecodeError
from shared.messages import ActionChunk, Observation
from training.device import select_device
from training.policy import PolicyModel, get_config, load_checkpoint
from training.policy.encoders import resize_image
from training.policy.model import check_noise_scale


def _inner_f32(limit: np.ndarray, toward: float) -> np.ndarray:
    """The float32 limits rounded inwards, so a clipped float32 chunk passes a float64 limit check."""
    f = limit.astype(np.float32)
    bad = (f < limit) if toward > 0 else (f > limit)
    return np.where(bad, np.nextafter(f, np.float32(toward)), f).astype(np.float32)


LOWER32, UPPER32 = _inner_f32(LOWER, np.inf), _inner_f32(UPPER, -np.inf)


class ObservationError(DecodeError):
    """An observation the policy cannot use; ``field`` names the culprit (e.g. ``images.wrist_left``)."""


@runtime_checkable
class Policy(Protocol):
    metadata: dict[str, Any]

    def infer(self, obs: Observation) -> ActionChunk: ...

    def reset(self) -> None: ...


def noise_seed(base_seed: int, obs: Observation) -> int:
    """A 63-bit generator seed from the base seed and the observation's content (images excluded: cheap)."""
    h = hashlib.blake2b(digest_size=8)
    h.update(int(base_seed).to_bytes(8, "little", signed=True))
    h.update(f"{obs.robot_id}\0{obs.step}\0{obs.instruction}".encode())
    for a in (obs.q, obs.dq, obs.last_command):
        h.update(np.ascontiguousarray(a, np.float32).tobytes())
    return int.from_bytes(h.digest(), "little") >> 1


def check_observation(obs: Observation, cameras: tuple[str, ...], camera_hw: tuple[int, int]) -> None:
    """Raise ObservationError unless every camera is there at the resolution the policy expects."""
    missing = [c for c in cameras if c not in obs.images]
    if missing:
        raise ObservationError(f"images.{missing[0]}", f"missing camera; the policy needs {list(cameras)}",
                               sorted(obs.images))
    want = (camera_hw[0], camera_hw[1], 3)
    for c in cameras:
        shape = tuple(obs.images.shape(c))
        if shape != want:
            raise ObservationError(f"images.{c}", f"image must be {want[0]}x{want[1]}x3 RGB uint8", list(shape))


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=4, thread_name_prefix="img")
    return _POOL


def _writable(a: np.ndarray) -> np.ndarray:
    """A contiguous array torch may wrap: decoded arrays are read-only views of the received bytes, and
    ``torch.from_numpy`` of a read-only array is undefined behaviour if written (and warns), so those are copied."""
    a = np.ascontiguousarray(a)
    return a if a.flags.writeable else a.copy()


def observation_batch(obs: Observation, cameras: tuple[str, ...], input_hw: tuple[int, int]) -> dict:
    """One Observation -> the model's batch dict (B = 1), on CPU; the model moves it to its device.

    The cameras are decoded (JPEG/PNG, if they came compressed) and resized to the model's input size in parallel
    threads (OpenCV releases the GIL) with ``training.policy.encoders.resize_image``, as training should do too.
    """

    def prepare(c: str) -> torch.Tensor:
        try:
            px = obs.images[c]
        except DecodeError as e:  # a JPEG that fails to decode surfaces on first access
            raise ObservationError(e.field, e.problem, e.value) from None
        return torch.from_numpy(_writable(resize_image(px, input_hw)))[None]

    images = dict(zip(cameras, _pool().map(prepare, cameras)))
    return {"images": images, "q": torch.from_numpy(_writable(np.asarray(obs.q, np.float32)))[None],
            "instruction": [obs.instruction]}


def chunk_for(obs: Observation, actions: np.ndarray, policy_id: str) -> ActionChunk:
    """The ActionChunk answering ``obs`` with ``actions`` (H, 24) at the control period, tagged ``policy_id``."""
    return ActionChunk.create(source=policy_id[:128], robot_id=obs.robot_id, obs_seq=obs.header.seq,
                              obs_stamp_ns=obs.header.stamp_ns, actions=actions, dt=CONTROL_DT,
                              policy_id=policy_id[:256])


class LocalModelPolicy:
    """Serves a PolicyModel in-process (thread-safe; one inference at a time)."""

    def __init__(self, model: PolicyModel, *, policy_id: str, trained: bool, seed: int = 0,
                 num_steps: int | None = None, clip_actions: bool = True, checkpoint: str | None = None,
                 extra: dict[str, Any] | None = None, noise_scale: float = 1.0):
        self.model = model.eval()
        self.config = model.config
        if self.config.action_dim != ACTION_DIM:
            raise ValueError(f"policy action_dim {self.config.action_dim} != contract's {ACTION_DIM}")
        self.seed, self.clip_actions = int(seed), clip_actions
        self.num_steps = int(num_steps or self.config.num_steps)
        self.noise_scale = check_noise_scale(noise_scale)  # 1: as trained; < 1: a lower sampling temperature
        self._lock = threading.Lock()
        self.metadata: dict[str, Any] = {
            "policy_id": policy_id, "trained": trained, "checkpoint": checkpoint, "model": self.config.name,
            "parameters": model.num_parameters(), "device": str(model.device), "action_dim": ACTION_DIM,
            "horizon": self.config.horizon, "dt": CONTROL_DT, "num_steps": self.num_steps, "noise_seed": self.seed,
            "noise_scale": self.noise_scale,
            "cameras": list(self.config.cameras), "camera_hw": list(self.config.camera_hw),
            "action_names": list(NAMES), "clip_actions": clip_actions, "extra": extra or {},
        }

    @classmethod
    def fresh(cls, config_name: str = "cpu-small", seed: int = 0, device: str = "auto", **kw) -> "LocalModelPolicy":
        """A freshly initialised (untrained) model, weights seeded by ``seed``."""
        cfg = get_config(config_name)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = PolicyModel(cfg)
        model.to(select_device(device))
        return cls(model, policy_id=f"{cfg.name}-init-seed{seed}", trained=False, seed=seed, **kw)

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "auto", seed: int = 0, **kw) -> "LocalModelPolicy":
        ckpt = load_checkpoint(path, select_device(device))
        pid = str(ckpt.extra.get("policy_id") or f"{ckpt.config.name}:{Path(path).name}")
        return cls(ckpt.model, policy_id=pid, trained=bool(ckpt.extra.get("trained", True)), seed=seed,
                   checkpoint=str(path), extra=ckpt.extra, **kw)

    def actions(self, obs: Observation) -> np.ndarray:
        """The raw chunk (horizon, 24) float32 for one observation."""
        check_observation(obs, self.config.cameras, self.config.camera_hw)
        batch = observation_batch(obs, self.config.cameras, self.config.input_hw)
        dev = self.model.device
        gen = torch.Generator(device=dev).manual_seed(noise_seed(self.seed, obs))
        with self._lock, torch.inference_mode():
            out = self.model.sample(batch, self.num_steps, generator=gen,
                                    noise_scale=self.noise_scale)[0].float().cpu().numpy()
        if not np.isfinite(out).all():
            raise RuntimeError("the model produced non-finite actions")
        return np.clip(out, LOWER32, UPPER32) if self.clip_actions else out

    def infer(self, obs: Observation) -> ActionChunk:
        return chunk_for(obs, self.actions(obs), self.metadata["policy_id"])

    def reset(self) -> None:
        """Stateless between calls: nothing to reset."""
