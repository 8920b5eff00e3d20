"""The service kit's transport-free parts: settings from env + generated flags, the shared field types, the
rate-limited logger and the API-key check."""

from __future__ import annotations

import logging

import pytest
from pydantic import Field, ValidationError
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared.kit import CommaList, Identifier, RateLimitedLog, authorized, default_instance, parse_settings, split_list
from shared.kit.types import ID_RE


class DemoSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EW2D_DEMO_", extra="forbid")
    port: int = Field(8000, ge=0, le=65535, description="HTTP port")
    robot_id: Identifier = "robot0"
    cameras: CommaList = Field(default_factory=lambda: ["top"])
    zenoh: bool = True
    rate: float = 1.5


def test_defaults_env_then_flags(monkeypatch):
    assert parse_settings(DemoSettings, []) == DemoSettings()
    monkeypatch.setenv("EW2D_DEMO_PORT", "9001")
    monkeypatch.setenv("EW2D_DEMO_CAMERAS", "top, wrist_left,wrist_right")
    monkeypatch.setenv("EW2D_DEMO_ZENOH", "false")
    s = parse_settings(DemoSettings, [])
    assert (s.port, s.cameras, s.zenoh) == (9001, ["top", "wrist_left", "wrist_right"], False)
    s = parse_settings(DemoSettings, ["--port", "9002", "--cameras", "a,b", "--zenoh", "--robot-id", "r-2"])
    assert (s.port, s.cameras, s.zenoh, s.robot_id) == (9002, ["a", "b"], True, "r-2")
    assert parse_settings(DemoSettings, ["--no-zenoh"]).zenoh is False


def test_a_bad_flag_exits_with_a_usage_error_naming_the_flag(capsys):
    with pytest.raises(SystemExit) as e:
        parse_settings(DemoSettings, ["--port", "99999"], prog="demo")
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--port" in err and "less than or equal to 65535" in err
    with pytest.raises(SystemExit):
        parse_settings(DemoSettings, ["--robot-id", "has space"])
    assert "--robot-id" in capsys.readouterr().err


def test_a_bad_env_var_is_named(monkeypatch, capsys):
    monkeypatch.setenv("EW2D_DEMO_RATE", "fast")
    with pytest.raises(SystemExit):
        parse_settings(DemoSettings, [])
    assert "EW2D_DEMO_RATE" in capsys.readouterr().err


def test_help_lists_every_field_with_its_env_var(capsys):
    with pytest.raises(SystemExit):
        parse_settings(DemoSettings, ["--help"])
    out = capsys.readouterr().out
    for flag, env in [("--port", "EW2D_DEMO_PORT"), ("--robot-id", "EW2D_DEMO_ROBOT_ID"),
                      ("--cameras", "EW2D_DEMO_CAMERAS"), ("--zenoh", "EW2D_DEMO_ZENOH")]:
        assert flag in out and env in out
    assert "--no-zenoh" in out and "HTTP port" in out


def test_ids_and_lists():
    assert split_list(" a, b ,,c ") == ["a", "b", "c"] and split_list('["x", "y"]') == ["x", "y"]
    assert split_list(None) == [] and split_list(("p",)) == ["p"]
    assert ID_RE.match(default_instance())
    with pytest.raises(ValidationError, match="robot_id"):
        DemoSettings(robot_id="x" * 65)
    for bad in ("", "a b", "a/b", "é"):
        assert not ID_RE.match(bad)


def test_rate_limited_log_logs_first_five_then_every_hundredth(caplog):
    limited = RateLimitedLog(logging.getLogger("ew2d.test.ratelog"), first=5, every=100)
    with caplog.at_level(logging.WARNING, logger="ew2d.test.ratelog"):
        for i in range(250):
            limited(logging.WARNING, "bad thing %d", i)
    msgs = [r.getMessage() for r in caplog.records]
    assert limited.count == 250
    assert msgs[:5] == [f"bad thing {i}" for i in range(5)]
    assert msgs[5:] == ["bad thing 99 [100 so far]", "bad thing 199 [200 so far]"]


@pytest.mark.parametrize("header, ok", [
    ("Api-Key s3cret", True), ("Bearer s3cret", True), ("bearer   s3cret ", True), ("Api-Key wrong", False),
    ("Basic s3cret", False), ("s3cret", False), ("", False), (None, False),
])
def test_api_key_check(header, ok):
    assert authorized(header, "s3cret") is ok
    assert authorized(header, None) is True  # no key configured: open
