"""Test-side bus client for the robot_sim service: a router process, the service process, collectors."""

from __future__ import annotations

import threading
from contextlib import contextmanager

from shared.bus import BusSettings, Subscriber, open_session
from shared.keys import Keys
from shared.messages import Observation, RobotStatus, TakeoverEvent
from tests.conftest import eventually, free_port, spawn, stop, wait_line

KEYS = Keys()


@contextmanager
def router_and_service(module: str, *flags: str):
    """Start ``python -m shared.bus`` on a free port and the service (client of it); yields (endpoint, proc)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = spawn("shared.bus", "--listen", endpoint)
    proc = None
    try:
        wait_line(router, "READY")
        env = {"EW2D_ZENOH_MODE": "client", "EW2D_ZENOH_CONNECT": endpoint, "EW2D_ZENOH_MULTICAST": "false",
               "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "EW2D_ROBOT_PORT": "0"}
        proc = spawn(module, *flags, env=env)
        wait_line(proc, "READY", timeout=120)
        yield endpoint, proc
    finally:
        if proc is not None:
            stop(proc)
        stop(router)


class Collector:
    """Keeps every Observation, RobotStatus and TakeoverEvent of one robot."""

    def __init__(self, session, robot_id: str):
        self.lock = threading.Lock()
        self.obs: list[Observation] = []
        self.status: list[RobotStatus] = []
        self.events: list[TakeoverEvent] = []
        self._subs = [
            Subscriber(session, KEYS.robot_obs(robot_id), Observation, lambda m, k: self._add(self.obs, m)),
            Subscriber(session, KEYS.robot_status(robot_id), RobotStatus, lambda m, k: self._add(self.status, m)),
            Subscriber(session, KEYS.robot_takeover(robot_id), TakeoverEvent,
                       lambda m, k: self._add(self.events, m)),
        ]

    def _add(self, lst, m):
        with self.lock:
            lst.append(m)

    def wait(self, pred, timeout: float = 10.0, what: str = "condition"):
        """``pred(collector)`` under the lock, until truthy (returned) or ``timeout`` s (AssertionError)."""

        def check():
            with self.lock:
                return pred(self)

        return eventually(check, timeout, what, interval=0.02)

    def close(self):
        for s in self._subs:
            s.close()


@contextmanager
def client(endpoint: str, robot_id: str):
    with open_session(BusSettings(mode="client", connect=[endpoint], multicast=False)) as session:
        col = Collector(session, robot_id)
        try:
            yield session, col
        finally:
            col.close()
