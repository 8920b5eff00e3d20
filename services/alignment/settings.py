"""Process settings of the alignment service: env vars with the ``EW2D_ALIGN_`` prefix; ``__main__`` flags
override them. Built once in ``__main__`` and passed down (tests build their own)."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


class AlignmentSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_ALIGN_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8010, ge=0, le=65535)  # 0 = any free port (printed in the READY line)
    # checkpoints to serve: paths, or names looked up as <model_dir>/<name>.safetensors; the first is the default
    checkpoint: Annotated[list[str], NoDecode] = Field(default_factory=list)
    model_dir: Path = Path("models")
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    fused: bool = True  # the fused inference path (same outputs as eager within 1e-4)
    torch_threads: int = Field(0, ge=0, le=256)  # 0 = torch's default
    api_key: str | None = None  # when set, /v1/* needs "Authorization: Bearer <key>" (or "Api-Key <key>")
    max_body_bytes: int = Field(32 << 20, ge=1024)
    max_image_side: int = Field(4096, ge=32)
    max_batch: int = Field(16, ge=1, le=256)
    jpeg_quality: int = Field(90, ge=1, le=100)
    # a liveliness token ew2d/alive/alignment/{instance} on the bus (EW2D_ZENOH_*); HTTP keeps serving without one
    zenoh: bool = True
    instance: str = Field(default_factory=lambda: f"{socket.gethostname()}-{os.getpid()}"[:64],
                          pattern=r"^[A-Za-z0-9_.\-]{1,64}$")

    @field_validator("checkpoint", mode="before")
    @classmethod
    def _split(cls, v):
        if v is None:
            return []
        if isinstance(v, str):
            return [s.strip() for s in v.split(",") if s.strip()]
        return list(v)
