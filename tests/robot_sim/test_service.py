"""``python -m services.robot_sim`` (real MuJoCo, three rendered cameras) as an OS process, talked to over a real
zenoh router process: 30 Hz observations with images, teleop and chunk execution, the mux, bad messages, the
watchdog, episode reset / score over the queryable, liveliness, clean SIGTERM."""

from __future__ import annotations

import numpy as np
import pytest

from shared.bus import request
from shared.bus.query import QueryError
from tests.robot_sim import service_checks as checks
from tests.robot_sim.bus_client import KEYS, client, router_and_service

pytest.importorskip("mujoco")
CAMS = ("top", "wrist_left", "wrist_right")
FLAGS = ("--robot-id", "sim3", "--seed", "3", "--image-height", "120", "--image-width", "160",
         "--hold-after-s", "0.15", "--stop-after-s", "0.5", "--status-hz", "30")


def test_mujoco_service_over_the_bus():
    with router_and_service("services.robot_sim", *FLAGS) as (endpoint, proc):
        with client(endpoint, "sim3") as (session, col):
            checks.check_alive(session, "sim3")
            first = checks.check_publishes_at_control_rate(col, CAMS, (120, 160))
            assert first.instruction  # the task's language instruction rides on every observation
            assert np.asarray(first.images["top"]).std() > 1.0  # a rendered scene, not a blank frame
            checks.check_takeover_teleop_and_chunks(session, col, "sim3")
            checks.check_survives_bad_messages_and_watchdog(session, col, "sim3")
            key = KEYS.robot_episode("sim3")
            st = request(session, key, {"op": "status"}, timeout=10.0)
            assert {"score", "success", "instruction", "step", "mode"} <= set(st) and st["mode"] == "stopped"
            rep = request(session, key, {"op": "reset", "seed": 11}, timeout=20.0)
            assert rep["ok"] and rep["reset"]["seed"] == 11 and rep["step"] == 0 and rep["mode"] == "idle"
            assert rep["score"] == 0 and rep["success"] is False
            n = len(col.obs)
            after = col.wait(lambda c: next((o for o in c.obs[n:] if o.step < 5 and o.mode == "idle"), None),
                             10.0, "an observation of the new episode")
            assert after.step < 5
            with pytest.raises(QueryError, match="seed: must be an integer"):
                request(session, key, {"op": "reset", "seed": "x"}, timeout=10.0)
        proc.terminate()
        assert proc.wait(15) == 0
