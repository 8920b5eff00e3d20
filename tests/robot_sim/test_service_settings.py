"""Service settings: env prefix EW2D_ROBOT_, flags over env over defaults, clear errors naming the field."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from services.robot_sim.settings import RobotSimSettings, parse_args


def test_flags_override_env_override_defaults(monkeypatch):
    monkeypatch.setenv("EW2D_ROBOT_SEED", "5")
    monkeypatch.setenv("EW2D_ROBOT_CAMERAS", "top,wrist_right")
    s = parse_args(["--robot-id", "r9", "--no-render", "--hold-after-s", "0.3", "--camera-hz", "15"])
    assert (s.robot_id, s.seed, s.cameras, s.render, s.hold_after_s, s.camera_hz) == (
        "r9", 5, ["top", "wrist_right"], False, 0.3, 15.0)
    assert parse_args(["--seed", "7"]).seed == 7
    cfg = parse_args(["--status-hz", "10", "--robot-id", "a"]).runtime_config()
    assert cfg.status_every == 3 and cfg.robot_id == "a" and cfg.source == "robot_sim/a"


def test_bad_values_name_the_field():
    with pytest.raises(ValidationError, match="stop_after_s"):
        RobotSimSettings(hold_after_s=2.0, stop_after_s=1.0)
    with pytest.raises(ValidationError, match="robot_id"):
        RobotSimSettings(robot_id="bad id!")
    with pytest.raises(ValidationError, match="image_format"):
        RobotSimSettings(image_format="gif")
