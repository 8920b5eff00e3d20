"""Zenoh session settings: env vars with the ``EW2D_ZENOH_`` prefix, or a zenoh config file (``ZENOH_CONFIG``).

    EW2D_ZENOH_MODE=client|peer|router        (default client: through the router; peer needs listen endpoints)
    EW2D_ZENOH_CONNECT=tcp/127.0.0.1:7447,...  endpoints to connect to (default: the local embedded router)
    EW2D_ZENOH_LISTEN=tcp/127.0.0.1:0,...      endpoints to listen on (default none)
    EW2D_ZENOH_MULTICAST=false                 multicast scouting (default off: explicit endpoints only)
    ZENOH_CONFIG=/path/to/zenoh.json5          a full zenoh config; the variables above, when set, override it
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Literal

import zenoh
from pydantic import AliasChoices, Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from shared.kit.types import split_list

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")


class BusSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_ZENOH_", extra="ignore")

    mode: Literal["peer", "client", "router"] = "client"
    connect: Annotated[list[str], NoDecode] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: Annotated[list[str], NoDecode] = Field(default_factory=list)
    multicast: bool = False
    config_file: Path | None = Field(default=None, validation_alias=AliasChoices("ZENOH_CONFIG", "EW2D_ZENOH_CONFIG_FILE", "config_file"))

    @field_validator("connect", "listen", mode="before")
    @classmethod
    def _endpoints(cls, v):
        v = split_list(v)
        for e in v:
            if not isinstance(e, str) or not _ENDPOINT.match(e):
                raise ValueError(f"bad zenoh endpoint {e!r}; expected e.g. tcp/127.0.0.1:7447")
        return v


def zenoh_config(settings: BusSettings) -> zenoh.Config:
    """Build the zenoh.Config: the config file if given, with explicitly set fields applied on top."""
    if settings.config_file is not None:
        if not settings.config_file.is_file():
            raise FileNotFoundError(f"ZENOH_CONFIG points at {settings.config_file}, which is not a file")
        conf = zenoh.Config.from_file(str(settings.config_file))
        overrides = settings.model_fields_set - {"config_file"}
    else:
        conf = zenoh.Config()
        overrides = {"mode", "connect", "listen", "multicast"}
    if "mode" in overrides:
        conf.insert_json5("mode", json.dumps(settings.mode))
    if "connect" in overrides:
        conf.insert_json5("connect/endpoints", json.dumps(settings.connect))
    if "listen" in overrides:
        conf.insert_json5("listen/endpoints", json.dumps(settings.listen))
    if "multicast" in overrides:
        conf.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast))
    return conf


def open_session(settings: BusSettings | None = None) -> zenoh.Session:
    """Open a zenoh session (use it with ``with``)."""
    return zenoh.open(zenoh_config(settings or BusSettings()))
