"""Process settings of the alignment service: env vars ``EW2D_ALIGN_*`` and the matching flags (``--help``),
generated from the fields by ``shared.kit.parse_settings``. Built once in ``__main__`` and passed down.

By default the service serves the model that ships with the repository, ``models/geoformer-default.safetensors``,
found relative to this package (not the current directory). ``--checkpoint`` names other models;
``--checkpoint none`` (or an empty value) serves no model.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from services.alignment.engine import DEFAULT_MODEL, REPO_MODELS
from shared.kit import CommaList, Identifier, default_instance


class AlignmentSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_ALIGN_", extra="ignore")

    host: str = Field("127.0.0.1", description="HTTP bind address")
    port: int = Field(8010, ge=0, le=65535, description="HTTP port (0 = any free port, printed in the READY line)")
    checkpoint: CommaList = Field(default_factory=lambda: [DEFAULT_MODEL], description="checkpoints to serve: "
                                  "paths, or names looked up as <model_dir>/<name>.safetensors, comma-separated; "
                                  "the first is the default; 'none' or empty: no model. The shipped "
                                  f"{DEFAULT_MODEL!r}, when absent, is skipped with a warning")
    model_dir: Path = Field(REPO_MODELS, description="folder where checkpoint names are looked up")
    device: str = Field("auto", description="auto | cpu | cuda | cuda:N")
    fused: bool = Field(True, description="the fused inference path (same outputs as eager within 1e-4)")
    torch_threads: int = Field(0, ge=0, le=256, description="torch CPU threads (0 = torch's default; on cores "
                               "shared with other processes 1 is the steadier choice)")
    api_key: str | None = Field(None, description="require 'Authorization: Bearer <key>' (or Api-Key) on /v1/*")
    max_body_bytes: int = Field(32 << 20, ge=1024, description="largest request body")
    max_image_side: int = Field(4096, ge=32, description="largest image side accepted")
    max_batch: int = Field(16, ge=1, le=256, description="most images in one batch request")
    jpeg_quality: int = Field(90, ge=1, le=100, description="JPEG quality of /v1/align?format=jpeg")
    zenoh: bool = Field(True, description="a liveliness token ew2d/alive/alignment/{instance} on the bus "
                        "(connects in the background; HTTP serves without it)")
    instance: Identifier = Field(default_factory=default_instance, description="instance name on the bus")

    @field_validator("checkpoint")
    @classmethod
    def _none_is_empty(cls, v: list[str]) -> list[str]:
        return [] if [s.lower() for s in v] == ["none"] else v
