"""Process settings of the inference service: env vars ``EW2D_INFER_*`` and the matching flags (``--help``),
generated from the fields by ``shared.kit.parse_settings``. Bus settings come from ``shared.bus.BusSettings``
(``EW2D_ZENOH_*``)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared.kit import CommaList, Identifier, default_instance

MODES = ("idle", "policy", "teleop", "hold", "stopped")
# the trained policy that ships with the repository (found relative to this package, not the current directory)
DEFAULT_POLICY = Path(__file__).resolve().parents[2] / "models" / "policy-default.safetensors"


def default_checkpoint() -> Path | None:
    """The shipped policy when the checkout has it, else None (a fresh, untrained model)."""
    return DEFAULT_POLICY if DEFAULT_POLICY.is_file() else None


class InferenceSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_INFER_", extra="ignore")

    # HTTP / websocket
    host: str = Field("127.0.0.1", description="HTTP bind address")
    port: int = Field(8000, ge=0, le=65535, description="HTTP port (0 = any free port, printed in the READY line)")
    ws_port: int | None = Field(None, ge=0, le=65535,
                                description="openpi websocket port (0 = any free port, printed in the READY line; "
                                            "default: the HTTP port + 1, any free one when that is 0)")
    http: bool = Field(True, description="serve HTTP and the openpi websocket")
    api_key: str | None = Field(None, description="require 'Authorization: Api-Key <key>' (or Bearer) on HTTP and ws")
    # model
    checkpoint: Path | None = Field(default_factory=default_checkpoint,
                                    description="policy checkpoint (.safetensors); default: the shipped "
                                    "models/policy-default.safetensors when present; 'none' = a fresh model")
    checkpoint_root: Path | None = Field(None, description="runtime swaps (POST /v1/checkpoint, needs --api-key) "
                                         "may only load checkpoints under this (default: the folder of --checkpoint)")
    max_body_mb: float = Field(16.0, gt=0.0, le=1024.0, description="HTTP request bodies above this get 413")
    config: str = Field("cpu-small", description="model config of the fresh model (cpu-small, gpu-base, ...)")
    seed: int = Field(0, description="weight init of the fresh model and base of the per-observation noise seed")
    num_steps: int | None = Field(None, ge=1, le=1000, description="flow-matching Euler steps (default: config's)")
    noise_scale: float = Field(1.0, ge=0.0, le=10.0,
                               description="flow-matching start noise x this (1: as trained; 0: deterministic)")
    device: str = Field("auto", description="auto | cpu | cuda | cuda:N")
    torch_threads: int = Field(1, ge=1, le=256, description="torch CPU threads (1 is fastest on shared CPUs)")
    clip_actions: bool = Field(True, description="clip chunks to the joint / hand limits")
    # zenoh
    zenoh: bool = Field(True, description="serve observations -> chunks on the bus (connects in the background)")
    instance: Identifier = Field(default_factory=default_instance, description="liveliness token / chunk source")
    cadence: Literal["asap", "every_k"] = Field("asap", description="asap: infer on the newest obs when free")
    every_k: int = Field(10, ge=1, description="cadence every_k: steps between chunks per robot")
    serve_modes: CommaList = Field(default_factory=lambda: ["idle", "policy", "hold", "teleop"],
                                   description="robot modes that get chunks")
    max_obs_age_s: float = Field(0.0, ge=0.0, description="> 0: skip observations older than this (sender clock)")
    workers: int = Field(1, ge=1, le=16, description="zenoh inference threads")

    @field_validator("checkpoint", mode="before")
    @classmethod
    def _none(cls, v):
        return None if isinstance(v, str) and v.strip().lower() in ("", "none") else v

    @field_validator("serve_modes")
    @classmethod
    def _modes(cls, v: list[str]) -> list[str]:
        bad = [m for m in v if m not in MODES]
        if bad:
            raise ValueError(f"unknown modes {bad}; valid: {', '.join(MODES)}")
        return v

    @model_validator(mode="after")
    def _ws_port(self) -> InferenceSettings:
        if self.ws_port is None:
            self.ws_port = self.port + 1 if 0 < self.port < 65535 else 0
        if self.checkpoint_root is None and self.checkpoint is not None:
            self.checkpoint_root = self.checkpoint.expanduser().resolve().parent
        return self
