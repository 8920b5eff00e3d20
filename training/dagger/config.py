"""``DaggerConfig``: one frozen dataclass for a DAgger collection run (lock-step or over the process loop)."""

from __future__ import annotations

import json
from pathlib import Path
from dataclasses import dataclass, field, replace

from robot_runtime import RuntimeConfig
from training.dagger.detector import DetectorConfig, detector_config
from training.dagger.operator import OperatorConfig
from training.dagger.recovery import STRATEGIES
from training.policy.checkpoint import read_metadata

DEFAULT_IMAGE_HW = (240, 320)  # robot_sim's default camera resolution


def checkpoint_camera_hw(checkpoint) -> tuple[int, int]:
    """(H, W) a policy checkpoint's observations must carry (its config's ``camera_hw``), from the header only."""
    try:
        hw = json.loads(read_metadata(checkpoint).get("config") or "{}").get("camera_hw")
    except (json.JSONDecodeError, AttributeError):
        hw = None
    if not (isinstance(hw, list) and len(hw) == 2 and all(isinstance(v, int) and v >= 8 for v in hw)):
        raise ValueError(f"checkpoint {checkpoint}: no valid config.camera_hw in its metadata (got {hw!r})")
    return int(hw[0]), int(hw[1])


@dataclass(frozen=True)
class DaggerConfig:
    detector: DetectorConfig | None = None  # None: the task's default (detector.DETECTOR_CONFIGS)
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    chunk_every: int = 10  # control ticks between policy chunks (each answers the newest observation)
    recovery_budget_s: float = 30.0  # the longest recovery plan (and takeover) allowed
    engage_timeout_s: float = 3.0  # the takeover must engage this soon after the operator starts
    strategies: tuple[str, ...] = STRATEGIES  # recovery strategies tried in the shadow, in order
    keep_failed: bool = False  # also store episodes whose recovery did not reach success
    render: bool = False  # cameras in the observations (a policy that looks needs them; the store keeps them)
    image_hw: tuple[int, int] | None = None  # None: the checkpoint's camera resolution (240x320 without one)
    cameras: tuple[str, ...] = ("top", "wrist_left", "wrist_right")
    policy_seed: int = 0  # the policy's noise seed base
    policy_device: str = "auto"  # a checkpoint's device: auto | cpu | cuda | cuda:N

    def __post_init__(self):
        if self.chunk_every < 1:
            raise ValueError(f"chunk_every: must be >= 1, got {self.chunk_every}")
        for name in ("recovery_budget_s", "engage_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        bad = [s for s in self.strategies if s not in STRATEGIES]
        if bad or not self.strategies:
            raise ValueError(f"strategies: a non-empty subset of {STRATEGIES}, got {self.strategies}")

    def image_hw_for(self, policy=None) -> tuple[int, int]:
        """The cameras' (H, W): the configured one, else the policy's (a checkpoint path, a PolicyModel or a
        Policy with ``metadata``: it is only served observations at the resolution it was trained on), else
        robot_sim's default (a callable policy that does not look)."""
        if self.image_hw is not None:
            return tuple(self.image_hw)
        if isinstance(policy, (str, Path)):
            return checkpoint_camera_hw(policy)
        hw = getattr(getattr(policy, "config", None), "camera_hw", None)
        if hw is None and isinstance(getattr(policy, "metadata", None), dict):
            hw = policy.metadata.get("camera_hw")
        return tuple(int(v) for v in hw) if hw else DEFAULT_IMAGE_HW

    def detector_for(self, task: str) -> DetectorConfig:
        return self.detector if self.detector is not None else detector_config(task)

    def with_(self, **changes) -> "DaggerConfig":
        return replace(self, **changes)
