"""Process settings of the inference service: env vars with the ``EW2D_INFER_`` prefix; ``__main__`` flags
override them. Bus settings come from ``shared.bus.BusSettings`` (``EW2D_ZENOH_*``)."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

MODES = ("idle", "policy", "teleop", "hold", "stopped")


def _default_instance() -> str:
    host = "".join(ch if ch.isalnum() or ch in "_.-" else "-" for ch in socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"


class InferenceSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_INFER_", extra="ignore")

    # HTTP / websocket
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    http: bool = True
    api_key: str | None = None  # when set: HTTP needs "Authorization: Api-Key <key>" (or Bearer), ws too
    # model
    checkpoint: Path | None = None  # none: a freshly initialised model (metadata says "trained": false)
    checkpoint_root: Path | None = None  # when set, runtime swaps may only load checkpoints under this folder
    config: str = "cpu-small"  # config of the fresh model when no checkpoint is given
    seed: int = 0  # weight init of the fresh model and base of the per-observation noise seed
    num_steps: int | None = Field(None, ge=1, le=1000)  # Euler steps (default: the model config's, 10)
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    torch_threads: int = Field(1, ge=1, le=256)  # 1 is fastest for this small model on shared CPUs
    clip_actions: bool = True  # clip chunks to the joint / hand limits
    # zenoh
    zenoh: bool = True
    instance: str = Field(default_factory=_default_instance, pattern=r"^[A-Za-z0-9_.\-]{1,64}$")
    cadence: Literal["asap", "every_k"] = "asap"  # asap: infer on the newest obs as soon as the last one is done
    every_k: int = Field(10, ge=1)  # cadence every_k: infer when obs.step advanced by >= k since the last chunk
    serve_modes: Annotated[list[str], NoDecode] = Field(default_factory=lambda: ["idle", "policy", "hold", "teleop"])
    max_obs_age_s: float = Field(0.0, ge=0.0)  # > 0: skip observations older than this (sender clock); 0 = off
    workers: int = Field(1, ge=1, le=16)  # zenoh inference threads (robots are served oldest-waiting first)

    @field_validator("serve_modes", mode="before")
    @classmethod
    def _modes(cls, v):
        if isinstance(v, str):
            v = [s.strip() for s in v.split(",") if s.strip()]
        bad = [m for m in v if m not in MODES]
        if bad:
            raise ValueError(f"unknown modes {bad}; valid: {', '.join(MODES)}")
        return v
