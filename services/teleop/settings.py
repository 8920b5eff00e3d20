"""Process settings of the teleop service: env vars ``EW2D_TELEOP_*`` and the matching flags (``shared.kit``).

    python -m services.teleop --robot-id robot0 --operator-id op1 --source bridge --port 8030
    python -m services.teleop --source synthetic --expert-store data/expert --synthetic realistic --auto-request

Flags win over env vars, env vars over the defaults. Built once in ``__main__`` and passed down.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from services.teleop.hygiene_config import HygieneConfig
from services.teleop.session import SessionConfig
from services.teleop.synthetic import SYNTHETIC_CONFIGS
from shared import action_layout as al
from shared.kit import Identifier, parse_settings


class TeleopSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_TELEOP_", extra="forbid")

    robot_id: Identifier = "robot0"
    operator_id: Identifier = "operator0"
    source: Literal["zenoh", "bridge", "synthetic"] = "zenoh"
    # the synthetic operator: a scripted expert episode replayed as a tracked person (starts with the robot)
    synthetic: str = "realistic"  # a name in services.teleop.synthetic.SYNTHETIC_CONFIGS
    synthetic_seed: int = 0
    expert_store: Path | None = None  # an EpisodeStore holding expert episodes (source R)
    expert_episode: Annotated[int, Field(ge=0)] = 0  # the index in it
    synthetic_speed: Annotated[float, Field(gt=0.0, le=4.0)] = 1.0  # replay speed (< 1: a slower operator)
    synthetic_still_s: Annotated[float, Field(ge=0.0, le=30.0)] = 1.0  # the operator holds the first pose this
    # long before the demonstration (time to take over: motion during the preview is not the robot's) and the
    # last one after it (the robot, a few ticks behind through the filter, settles)
    control_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = al.CONTROL_HZ  # the robot's rate
    auto_request: bool = False  # request a takeover whenever the preview is aligned (operators without buttons)
    realign_after_s: Annotated[float, Field(gt=0.0)] = 1.0  # auto_request: re-anchor a preview misaligned this long
    arm_tolerance: Annotated[float, Field(gt=0.0)] = 0.35  # rad; as the robot's takeover tolerance
    hand_tolerance: Annotated[float, Field(gt=0.0)] = 0.35  # normalised
    retry_after_s: Annotated[float, Field(ge=0.0)] = 1.0  # after a rejection
    reply_timeout_s: Annotated[float, Field(gt=0.0)] = 1.0  # an unanswered request is given up
    request_wait_s: Annotated[float, Field(gt=0.0)] = 1.0  # a request waits this long for usable input, then expires
    # input hygiene (services.teleop.hygiene_config.HygieneConfig)
    max_arrival_age_s: Annotated[float, Field(gt=0.0)] = 0.05
    max_device_age_s: Annotated[float, Field(gt=0.0)] = 0.1
    gap_budget_s: Annotated[float, Field(gt=0.0)] = 0.1  # bridged up to this, then HOLD
    release_after_s: Annotated[float, Field(gt=0.0)] = 1.0  # HOLD this long, then release the robot
    calibration_file: Path | None = None  # the operator's pivot calibration: loaded at start when it exists,
    # written by the routine (POST /v1/calibration); not used by the synthetic source (it knows its own geometry)
    record: Path | None = None  # DAgger recording root (needs services.teleop.recorder)
    # HTTP: /healthz, POST /v1/takeover and /v1/release, the websocket bridge when source=bridge
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8030  # 0 = any free port (printed in the READY line)
    api_key: str | None = None  # when set, /v1/* and the bridge need "Authorization: Api-Key <key>" (or Bearer)

    @model_validator(mode="after")
    def _check(self):
        if self.synthetic not in SYNTHETIC_CONFIGS:
            raise ValueError(f"synthetic: unknown config {self.synthetic!r}; valid: {', '.join(SYNTHETIC_CONFIGS)}")
        if self.source == "synthetic" and self.expert_store is None:
            raise ValueError("expert_store: the synthetic source replays an expert episode; give its EpisodeStore")
        if self.release_after_s <= self.gap_budget_s:
            raise ValueError(f"release_after_s ({self.release_after_s}) must exceed gap_budget_s "
                             f"({self.gap_budget_s})")
        return self

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz

    def session_config(self) -> SessionConfig:
        return SessionConfig(operator_id=self.operator_id, arm_tolerance=self.arm_tolerance,
                             hand_tolerance=self.hand_tolerance, auto_request=self.auto_request,
                             realign_after_s=self.realign_after_s,
                             retry_after_s=self.retry_after_s, reply_timeout_s=self.reply_timeout_s,
                             request_wait_s=self.request_wait_s,
                             dt=self.control_dt,
                             calibration_file=None if self.calibration_file is None else str(self.calibration_file))

    def hygiene_config(self) -> HygieneConfig:
        return HygieneConfig(max_arrival_age_s=self.max_arrival_age_s, max_device_age_s=self.max_device_age_s,
                             gap_budget_s=self.gap_budget_s, release_after_s=self.release_after_s)


def parse_args(argv: list[str] | None = None) -> TeleopSettings:
    return parse_settings(TeleopSettings, argv, prog="python -m services.teleop",
                          description="EgoWild2Dex teleop: operator input -> robot commands, takeover")
