"""The robot_sim service entry point as an OS process (FakeRobot backend), talked to over a real zenoh router
process: publishes at the control rate, executes teleop and chunks, ignores chunks while teleop is engaged,
survives bad messages, watchdog hold/stop, liveliness, clean SIGTERM."""

from __future__ import annotations

import pytest

from shared.bus import request
from shared.bus.query import QueryError
from tests.robot_sim import service_checks as checks
from tests.robot_sim.bus_client import KEYS, client, router_and_service

FLAGS = ("--robot-id", "fake7", "--cameras", "top,wrist_left", "--image-height", "24", "--image-width", "32",
         "--hold-after-s", "0.15", "--stop-after-s", "0.5", "--status-hz", "30")


def test_fake_backend_service_over_the_bus():
    with router_and_service("tests.robot_sim.fake_service", *FLAGS) as (endpoint, proc):
        with client(endpoint, "fake7") as (session, col):
            checks.check_alive(session, "fake7")
            checks.check_publishes_at_control_rate(col, ("top", "wrist_left"), (24, 32))
            checks.check_takeover_teleop_and_chunks(session, col, "fake7")
            checks.check_survives_bad_messages_and_watchdog(session, col, "fake7")
            with pytest.raises(QueryError, match="not episodic"):
                request(session, KEYS.robot_episode("fake7"), {"op": "reset", "task": None}, timeout=5.0)
            with pytest.raises(QueryError, match="op: unknown"):
                request(session, KEYS.robot_episode("fake7"), {"op": "jump"}, timeout=5.0)
            assert request(session, KEYS.robot_episode("fake7"), {"op": "status"})["mode"] == "stopped"
        proc.terminate()
        assert proc.wait(10) == 0
