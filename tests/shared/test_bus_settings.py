"""Bus settings: env vars with the EW2D_ZENOH_ prefix, or a ZENOH_CONFIG file."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from shared.bus import BusSettings, zenoh_config


def _get(conf, key):
    return json.loads(conf.get_json(key))


def test_defaults_connect_to_the_local_router_without_multicast(monkeypatch):
    for k in ("EW2D_ZENOH_MODE", "EW2D_ZENOH_CONNECT", "EW2D_ZENOH_LISTEN", "EW2D_ZENOH_MULTICAST", "ZENOH_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    conf = zenoh_config(BusSettings())
    assert _get(conf, "mode") == "client"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(conf, "scouting/multicast/enabled") is False


def test_env_vars_override(monkeypatch):
    monkeypatch.setenv("EW2D_ZENOH_MODE", "client")
    monkeypatch.setenv("EW2D_ZENOH_CONNECT", "tcp/127.0.0.1:9000, tcp/127.0.0.1:9001")
    monkeypatch.setenv("EW2D_ZENOH_LISTEN", '["tcp/127.0.0.1:0"]')
    s = BusSettings()
    assert s.mode == "client" and s.connect == ["tcp/127.0.0.1:9000", "tcp/127.0.0.1:9001"]
    assert _get(zenoh_config(s), "listen/endpoints") == ["tcp/127.0.0.1:0"]


def test_bad_endpoint_and_mode_are_named(monkeypatch):
    monkeypatch.setenv("EW2D_ZENOH_CONNECT", "127.0.0.1:7447")
    with pytest.raises(ValidationError, match="bad zenoh endpoint"):
        BusSettings()
    monkeypatch.delenv("EW2D_ZENOH_CONNECT")
    with pytest.raises(ValidationError, match="mode"):
        BusSettings(mode="server")


def test_config_file_is_used_and_explicit_fields_override_it(tmp_path, monkeypatch):
    f = tmp_path / "zenoh.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7999"] } }')
    monkeypatch.setenv("ZENOH_CONFIG", str(f))
    monkeypatch.delenv("EW2D_ZENOH_MODE", raising=False)
    monkeypatch.delenv("EW2D_ZENOH_CONNECT", raising=False)
    conf = zenoh_config(BusSettings())
    assert _get(conf, "mode") == "client" and _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7999"]
    monkeypatch.setenv("EW2D_ZENOH_MODE", "peer")
    conf = zenoh_config(BusSettings())
    assert _get(conf, "mode") == "peer" and _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7999"]
    monkeypatch.setenv("ZENOH_CONFIG", str(tmp_path / "missing.json5"))
    with pytest.raises(FileNotFoundError, match="missing.json5"):
        zenoh_config(BusSettings())
