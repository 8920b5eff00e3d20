"""Process settings of the robot_sim service: env vars ``EW2D_ROBOT_*`` and the matching command-line flags,
generated from the fields by ``shared.kit.parse_settings``.

    python -m services.robot_sim --robot-id robot0 --task open_box --seed 0 --objects seen --camera-hz 30

Flags win over env vars, env vars over the defaults. Built once in ``__main__`` and passed down.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from robot_runtime import RuntimeConfig
from shared.kit import CommaList, Identifier, parse_settings


class RobotSimSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_ROBOT_", extra="forbid")

    robot_id: Identifier = "robot0"
    task: str = "open_box"
    seed: int = 0
    objects: Literal["seen", "unseen"] = "seen"  # the task's object set (unseen: held-out shapes and colours)
    image_height: Annotated[int, Field(ge=8, le=2048)] = 240
    image_width: Annotated[int, Field(ge=8, le=2048)] = 320
    cameras: CommaList = Field(default_factory=lambda: ["top", "wrist_left", "wrist_right"])
    camera_hz: Annotated[float, Field(ge=0.0, le=120.0)] = 30.0  # 0: no images (state only)
    control_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 30.0
    physics_dt: Annotated[float, Field(gt=0.0)] | None = None  # None: the simulator's default
    render: bool = True
    gl_backend: Literal["egl", "osmesa"] = "egl"
    # Mesa's software rasteriser (llvmpipe, used where there is no GPU) starts one thread per core; next to the
    # policy on a small CPU that contention doubles obs->chunk latency. 0: Mesa's default. An LP_NUM_THREADS
    # already in the environment wins. Ignored by GPU drivers.
    render_threads: Annotated[int, Field(ge=0, le=256)] = 1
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
    # HTTP: /healthz (bus state, mode, tick) and /v1/status (the latest RobotStatus); served without the bus
    http: bool = True
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8020  # 0 = any free port (printed in the READY line)
    api_key: str | None = None  # when set, /v1/* needs "Authorization: Api-Key <key>" (or Bearer)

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
    return parse_settings(RobotSimSettings, argv, prog="python -m services.robot_sim",
                          description="MuJoCo robot emulator + robot runtime on the zenoh bus")
