"""Simulator configuration: a frozen dataclass and a named registry (unknown names list the valid ones)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from shared import action_layout as al

# Per-joint gains of the MIT PD law (paper eq. (18), Appendix A) for one arm (joint1..joint6) and one hand (six
# driven channels, per rad).
ARM_KP = (80.0, 80.0, 80.0, 20.0, 20.0, 10.0)  # N m / rad
ARM_KD = (6.0, 6.0, 3.5, 0.7, 0.7, 0.5)  # N m s / rad
ARM_TORQUE_LIMIT = (20.0, 20.0, 20.0, 8.0, 8.0, 5.0)  # N m
HAND_KP = (1.5, 1.5, 1.5, 1.5, 1.5, 1.5)
HAND_KD = (0.06, 0.06, 0.06, 0.06, 0.06, 0.06)
HAND_TORQUE_LIMIT = (0.5, 1.1, 2.0, 2.0, 2.0, 2.0)  # the Revo2 joint efforts from the figures


def _per_channel(arm: tuple[float, ...], hand: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(v) for g in al.GROUPS for v in (arm if g.kind == "arm" else hand))


@dataclass(frozen=True)
class SimConfig:
    """MuJoCo bimanual emulator settings. Gains and limits are 24-tuples in the shared action layout order."""

    robot_id: str = "robot0"
    task: str = "open_box"
    seed: int = 0
    image_hw: tuple[int, int] = (240, 320)
    cameras: tuple[str, ...] = ("top", "wrist_left", "wrist_right")
    control_dt: float = al.CONTROL_DT
    physics_dt: float = 1.0 / 600.0
    kp: tuple[float, ...] = field(default_factory=lambda: _per_channel(ARM_KP, HAND_KP))
    kd: tuple[float, ...] = field(default_factory=lambda: _per_channel(ARM_KD, HAND_KD))
    torque_limit: tuple[float, ...] = field(default_factory=lambda: _per_channel(ARM_TORQUE_LIMIT, HAND_TORQUE_LIMIT))
    gravity_compensation: bool = True  # the arm firmware's gravity compensation (a passive force, not part of eq. (18))
    render: bool = True
    gl_backend: str = "egl"  # "egl" | "osmesa"; falls back to the other one when it cannot start
    camera_fovy_deg: float = 42.5  # Intel RealSense D435 colour camera, vertical field of view
    max_episode_s: float = 60.0
    objects: str = "seen"  # "seen" (the objects of the training data) | "unseen" (held out: tasks.object_sets)

    def __post_init__(self):
        for name in ("kp", "kd", "torque_limit"):
            v = np.asarray(getattr(self, name), float)
            if v.shape != (al.ACTION_DIM,) or not np.isfinite(v).all() or (v < 0).any():
                raise ValueError(f"{name}: must be {al.ACTION_DIM} finite non-negative values (got shape {v.shape})")
        if self.physics_dt <= 0 or self.control_dt <= 0:
            raise ValueError("control_dt and physics_dt must be positive")
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"control_dt / physics_dt must be an integer, got {ratio:.4f}")
        if len(self.image_hw) != 2 or min(self.image_hw) < 8:
            raise ValueError(f"image_hw must be (H, W) with both >= 8, got {self.image_hw}")
        if self.gl_backend not in ("egl", "osmesa"):
            raise ValueError(f"gl_backend must be 'egl' or 'osmesa', got {self.gl_backend!r}")
        if self.objects not in ("seen", "unseen"):
            raise ValueError(f"objects: unknown object set {self.objects!r}; valid: seen, unseen")
        from services.robot_sim.model.names import CAMERAS  # noqa: PLC0415 (no mujoco import here)
        bad = [c for c in self.cameras if c not in CAMERAS]
        if bad:
            raise ValueError(f"cameras: unknown {bad}; valid: {', '.join(CAMERAS)}")

    @property
    def substeps(self) -> int:
        return int(round(self.control_dt / self.physics_dt))

    def with_(self, **changes) -> "SimConfig":
        return replace(self, **changes)


SIM_CONFIGS: dict[str, SimConfig] = {
    "open_box": SimConfig(task="open_box"),
    "pick_place": SimConfig(task="pick_place"),
    "open_box_fast": SimConfig(task="open_box", render=False),
    "pick_place_fast": SimConfig(task="pick_place", render=False),
    "open_box_small": SimConfig(task="open_box", image_hw=(120, 160)),
}


def get_config(name: str) -> SimConfig:
    try:
        return SIM_CONFIGS[name]
    except KeyError:
        raise KeyError(f"unknown sim config {name!r}; valid: {', '.join(sorted(SIM_CONFIGS))}") from None
