"""Process settings of the robot_sim service: env vars ``EW2D_ROBOT_*`` and the matching command-line flags.

    python -m services.robot_sim --robot-id robot0 --task open_box --seed 0 --camera-hz 30 --hold-after-s 0.2

Flags win over env vars, env vars over the defaults. Built once in ``__main__`` and passed down.
"""

from __future__ import annotations

import argparse
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from services.robot_sim.runtime import RuntimeConfig


class RobotSimSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_ROBOT_", extra="forbid")

    robot_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")] = "robot0"
    task: str = "open_box"
    seed: int = 0
    image_height: Annotated[int, Field(ge=8, le=2048)] = 240
    image_width: Annotated[int, Field(ge=8, le=2048)] = 320
    cameras: Annotated[list[str], NoDecode] = Field(default_factory=lambda: ["top", "wrist_left", "wrist_right"])
    camera_hz: Annotated[float, Field(ge=0.0, le=120.0)] = 30.0  # 0: no images (state only)
    control_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 30.0
    physics_dt: Annotated[float, Field(gt=0.0)] | None = None  # None: the simulator's default
    render: bool = True
    gl_backend: Literal["egl", "osmesa"] = "egl"
    hold_after_s: Annotated[float, Field(ge=0.0)] = 0.2  # no fresh command this long -> hold the last safe one
    stop_after_s: Annotated[float, Field(gt=0.0)] = 1.0  # ... this long -> safe stop
    rate_scale: Annotated[float, Field(gt=0.0, le=10.0)] = 1.0  # x shared.action_layout.MAX_RATE per step
    status_hz: Annotated[float, Field(gt=0.0)] = 10.0
    image_format: Literal["jpeg", "png", "raw"] = "jpeg"
    jpeg_quality: Annotated[int, Field(ge=1, le=100)] = 90
    takeover_arm_tolerance: Annotated[float, Field(gt=0.0)] = 0.35  # rad
    takeover_hand_tolerance: Annotated[float, Field(gt=0.0)] = 0.35  # normalised
    episode_timeout_s: Annotated[float, Field(gt=0.0)] = 30.0
    realtime_priority: Annotated[int, Field(ge=0, le=99)] = 10  # SCHED_FIFO for the control thread (0: off)
    gil_switch_interval_s: Annotated[float, Field(ge=0.0, le=0.1)] = 0.0005  # 0: keep Python's 5 ms

    @field_validator("cameras", mode="before")
    @classmethod
    def _split(cls, v):
        if isinstance(v, str):
            v = [s.strip() for s in v.split(",") if s.strip()]
        return v

    @model_validator(mode="after")
    def _times(self):
        if self.stop_after_s <= self.hold_after_s:
            raise ValueError(f"stop_after_s ({self.stop_after_s}) must be longer than hold_after_s "
                             f"({self.hold_after_s})")
        return self

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz

    def runtime_config(self) -> RuntimeConfig:
        return RuntimeConfig(
            robot_id=self.robot_id, control_dt=self.control_dt, hold_after_s=self.hold_after_s,
            stop_after_s=self.stop_after_s, rate_scale=self.rate_scale,
            status_every=max(1, round(self.control_hz / self.status_hz)),
            takeover_arm_tolerance=self.takeover_arm_tolerance, takeover_hand_tolerance=self.takeover_hand_tolerance,
            source=f"robot_sim/{self.robot_id}")


def parse_args(argv: list[str] | None = None) -> RobotSimSettings:
    """Flags for every setting (``--robot-id``, ``--camera-hz``, ``--no-render`` ...) on top of the env vars."""
    ap = argparse.ArgumentParser(prog="python -m services.robot_sim",
                                 description="MuJoCo robot emulator + robot runtime on the zenoh bus")
    for name, f in RobotSimSettings.model_fields.items():
        flag = "--" + name.replace("_", "-")
        env = f"env EW2D_ROBOT_{name.upper()}"
        if f.annotation is bool:
            ap.add_argument(flag, dest=name, action=argparse.BooleanOptionalAction, default=None,
                            help=f"({env}; default {f.default})")
        else:
            default = f.default_factory() if f.default_factory else f.default
            ap.add_argument(flag, dest=name, default=None, help=f"({env}; default {default})")
    args = ap.parse_args(argv)
    overrides = {k: v for k, v in vars(args).items() if v is not None}
    return RobotSimSettings(**overrides)
