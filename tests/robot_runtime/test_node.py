"""The bus adapter with FakeRobot backends, on real zenoh sessions (peer to peer on loopback): the liveliness token
carries the service name the driver gives, observations flow, episode requests are served (and refused for a
robot that is not episodic), and stopping the node undeclares its token."""

from __future__ import annotations

import threading
from contextlib import contextmanager

import pytest

from robot_runtime import RuntimeConfig
from robot_runtime.node import run_node
from shared.bus import BusSettings, Subscriber, alive_services, open_session, request
from shared.bus.query import QueryError
from shared.keys import Keys
from shared.messages import Observation
from tests.conftest import eventually, free_port
from tests.fakes import FakeEpisodicRobot, FakeRobot

KEYS = Keys("ew2dnodetest")


class Node:
    """``run_node`` on its own thread; ``stop()`` ends it and returns its tick statistics (``end()`` just ends it)."""

    def __init__(self, robot, session, config: RuntimeConfig, **kwargs):
        self._stop, self._ready, self._result = threading.Event(), threading.Event(), {}
        self._thread = threading.Thread(target=self._run, args=(robot, session, config, kwargs), name="node")
        self._thread.start()
        eventually(lambda: self._ready.is_set() or not self._thread.is_alive(), 30.0, "run_node ready")
        assert self._thread.is_alive(), f"run_node ended early: {self._result}"

    def _run(self, robot, session, config, kwargs):
        try:
            self._result["stats"] = run_node(robot, session, KEYS, config, camera_hz=30.0, stop=self._stop,
                                             on_ready=self._ready.set, **kwargs)
        except Exception as e:  # reported by the test, not lost in the thread
            self._result["error"] = e

    def end(self) -> None:
        self._stop.set()
        self._thread.join(15.0)

    def stop(self):
        self.end()
        assert not self._thread.is_alive(), "run_node did not return after stop"
        assert "error" not in self._result, self._result
        return self._result["stats"]


@contextmanager
def served(robot, config: RuntimeConfig, **kwargs):
    """The node on one peer session (listening on a free port), a client peer session connected to it, and the
    observations the client receives: yields (client, observations, node)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with robot, open_session(BusSettings(mode="peer", listen=[endpoint], connect=[], multicast=False)) as session:
        n = Node(robot, session, config, **kwargs)
        try:
            with open_session(BusSettings(mode="peer", connect=[endpoint], listen=[], multicast=False)) as client:
                obs: list[Observation] = []
                sub = Subscriber(client, KEYS.robot_obs(config.robot_id), Observation, lambda m, k: obs.append(m))
                try:
                    yield client, obs, n
                finally:
                    sub.close()
        finally:
            n.end()


def _alive(client) -> list[tuple[str, str]]:
    return alive_services(client, KEYS, timeout=0.5)


def test_a_driver_names_its_liveliness_token_and_serves_episodes():
    robot = FakeEpisodicRobot("arm7", cameras=("top",), image_hw=(16, 24))
    cfg = RuntimeConfig(robot_id="arm7", source="piper_driver/arm7")
    with served(robot, cfg, service="piper_driver") as (client, obs, node):
        eventually(lambda: ("piper_driver", "arm7") in _alive(client), 15.0, "liveliness token piper_driver/arm7")
        first = eventually(lambda: next((o for o in obs if o.images), None), 15.0, "an observation with images")
        assert first.header.source == "piper_driver/arm7" and first.images["top"].shape == (16, 24, 3)
        assert first.instruction == "do the reach task"
        rep = request(client, KEYS.robot_episode("arm7"), {"op": "reset", "seed": 4}, timeout=10.0)
        assert rep["ok"] and rep["reset"]["seed"] == 4 and rep["mode"] == "idle" and robot.resets == 1
        with pytest.raises(QueryError, match="seed: must be an integer"):
            request(client, KEYS.robot_episode("arm7"), {"op": "reset", "seed": "x"}, timeout=10.0)
        stats = node.stop()
        assert stats.summary()["ticks"] > 0
        eventually(lambda: ("piper_driver", "arm7") not in _alive(client), 15.0, "token undeclared at stop")


def test_without_a_service_name_the_token_takes_the_service_part_of_the_source():
    cfg = RuntimeConfig(robot_id="r9", source="x_driver/r9")
    with served(FakeRobot("r9", cameras=()), cfg) as (client, obs, node):
        eventually(lambda: ("x_driver", "r9") in _alive(client), 15.0, "liveliness token x_driver/r9")
        eventually(lambda: obs, 15.0, "an observation")
        with pytest.raises(QueryError, match="FakeRobot is not episodic"):
            request(client, KEYS.robot_episode("r9"), {"op": "reset"}, timeout=10.0)
        assert request(client, KEYS.robot_episode("r9"), {"op": "status"}, timeout=10.0)["instruction"] == ""
        node.stop()
