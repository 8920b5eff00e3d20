"""The launcher starts teleop: with the synthetic operator when an expert episode store is available, else with
the zenoh source, saying so in its log; an ``EW2D_TELEOP_SOURCE`` in the environment wins."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import pytest

from services.launcher import service_args
from tests.conftest import REPO, free_port
from tests.teleop.loop_rig import make_expert_store


@pytest.fixture(scope="module")
def expert_store(tmp_path_factory):
    return make_expert_store(tmp_path_factory.mktemp("expert"))


def test_teleop_gets_the_synthetic_operator_only_with_an_expert_store(expert_store, tmp_path, monkeypatch, caplog):
    monkeypatch.delenv("EW2D_TELEOP_SOURCE", raising=False)
    caplog.set_level(logging.INFO, "ew2d.launcher")
    assert service_args("teleop", expert_store) == ["--source", "synthetic", "--expert-store", expert_store]
    assert service_args("teleop", "") == ["--source", "zenoh"]
    assert "no expert episode store given" in caplog.text
    assert service_args("teleop", str(tmp_path / "missing")) == ["--source", "zenoh"]
    assert "not usable" in caplog.text and "dataset.json missing" in caplog.text
    assert service_args("robot_sim", expert_store) == []
    monkeypatch.setenv("EW2D_TELEOP_SOURCE", "bridge")
    assert service_args("teleop", expert_store) == []


def test_the_launcher_starts_teleop_on_its_router(expert_store):
    env = {k: v for k, v in os.environ.items() if not k.startswith("EW2D_")}
    out = subprocess.run([sys.executable, "-m", "services.launcher", "--only", "teleop", "--duration", "6",
                          "--listen", f"tcp/127.0.0.1:{free_port()}", "--expert-store", expert_store],
                         cwd=REPO, capture_output=True, text=True, timeout=90, env={**env, "EW2D_TELEOP_PORT": "0"})
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-2000:]
    assert "synthetic operator replaying" in log and "started teleop" in log and "teleop/operator0 up" in log
