"""Zenoh session settings: env vars with the ``EW2D_ZENOH_`` prefix, or a zenoh config file (``ZENOH_CONFIG``).

    EW2D_ZENOH_MODE=client|peer|router        (default client: through the router; peer needs listen endpoints)
    EW2D_ZENOH_CONNECT=tcp/127.0.0.1:7447,...  endpoints to connect to (default: the local embedded router)
    EW2D_ZENOH_LISTEN=tcp/127.0.0.1:0,...      endpoints to listen on (default none)
    EW2D_ZENOH_MULTICAST=false                 multicast scouting (default off: explicit endpoints only)
    ZENOH_CONFIG=/path/to/zenoh.json5          a full zenoh config; the variables above, when set, override it
    EW2D_ZENOH_TLS_ROOT_CA / _TLS_CERTIFICATE / _TLS_PRIVATE_KEY / _TLS_MTLS   TLS and mutual TLS (tls/ endpoints)
    EW2D_ZENOH_ACL_DRIVERS / _ACL_ROBOTS / _ACL_ROUTERS   the router's ACL by certificate common name

TLS and the ACL are off unless set; ``shared.bus.security`` says what they grant. The router
(``python -m shared.bus``) reads the same variables for its TLS and ACL; its endpoints come from its flags.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Literal

import zenoh
from pydantic import AliasChoices, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from shared.bus.security import robot_acl, tls_entries
from shared.keys import Keys
from shared.kit.types import CommaList, split_list

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")


class BusSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_ZENOH_", extra="ignore")

    mode: Literal["peer", "client", "router"] = "client"
    connect: Annotated[list[str], NoDecode] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: Annotated[list[str], NoDecode] = Field(default_factory=list)
    multicast: bool = False
    config_file: Path | None = Field(default=None, validation_alias=AliasChoices("ZENOH_CONFIG", "EW2D_ZENOH_CONFIG_FILE", "config_file"))
    # TLS (endpoints tls/host:port): the CA that signed the peers' certificates, this node's certificate and key
    tls_root_ca: Path | None = None
    tls_certificate: Path | None = None
    tls_private_key: Path | None = None
    tls_mtls: bool = False  # mutual TLS: a router refuses sessions without a certificate of tls_root_ca
    # the router's ACL (router mode only), by certificate common name: see shared.bus.security
    acl_drivers: CommaList = Field(default_factory=list)
    acl_robots: CommaList = Field(default_factory=list)
    acl_routers: CommaList = Field(default_factory=list)

    @field_validator("connect", "listen", mode="before")
    @classmethod
    def _endpoints(cls, v):
        v = split_list(v)
        for e in v:
            if not isinstance(e, str) or not _ENDPOINT.match(e):
                raise ValueError(f"bad zenoh endpoint {e!r}; expected e.g. tcp/127.0.0.1:7447")
        return v

    @field_validator("tls_root_ca", "tls_certificate", "tls_private_key")
    @classmethod
    def _file(cls, v: Path | None) -> Path | None:
        if v is not None and not v.is_file():
            raise ValueError(f"{v} is not a file")
        return v

    @model_validator(mode="after")
    def _tls(self) -> BusSettings:
        if (self.tls_certificate is None) != (self.tls_private_key is None):
            raise ValueError("tls_private_key: give tls_certificate and tls_private_key together")
        if self.tls_mtls:
            missing = [n for n in ("tls_root_ca", "tls_certificate", "tls_private_key") if getattr(self, n) is None]
            if missing:
                raise ValueError(f"{missing[0]}: mutual TLS (tls_mtls) needs tls_root_ca, tls_certificate and "
                                 "tls_private_key")
        if (self.acl_drivers or self.acl_robots or self.acl_routers) and not self.tls_mtls:
            raise ValueError("acl_drivers: the ACL names clients by their certificate's common name: set tls_mtls "
                             "with tls_root_ca, tls_certificate and tls_private_key")
        return self

    @property
    def acl(self) -> bool:
        return bool(self.acl_drivers or self.acl_robots or self.acl_routers)


def apply_security(conf: zenoh.Config, settings: BusSettings, keys: Keys | None = None, *,
                   router: bool = False) -> zenoh.Config:
    """Insert the TLS entries, and on a router the ACL (built on ``keys``' prefix), into ``conf``."""
    tls = tls_entries(settings.tls_root_ca, settings.tls_certificate, settings.tls_private_key, settings.tls_mtls)
    for name, value in tls.items():
        conf.insert_json5(f"transport/link/tls/{name}", json.dumps(value))
    if router and settings.acl:
        acl = robot_acl(keys or Keys.from_env(), drivers=settings.acl_drivers, robots=settings.acl_robots,
                        routers=settings.acl_routers)
        conf.insert_json5("access_control", json.dumps(acl))
    return conf


def zenoh_config(settings: BusSettings, keys: Keys | None = None) -> zenoh.Config:
    """Build the zenoh.Config: the config file if given, with explicitly set fields applied on top, then TLS (and,
    in router mode, the ACL on ``keys``' prefix, default ``Keys.from_env()``)."""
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
    return apply_security(conf, settings, keys, router=settings.mode == "router")


def open_session(settings: BusSettings | None = None) -> zenoh.Session:
    """Open a zenoh session (use it with ``with``)."""
    return zenoh.open(zenoh_config(settings or BusSettings()))
