"""BusConnection: a session opened in the background while no router exists, joined when one appears, kept
across a router restart (declarations survive), with the state a /healthz reports. The router is a real process."""

from __future__ import annotations

import threading

import numpy as np

from shared.bus import BusConnection, BusSettings, Publisher, Subscriber, alive_services, open_session
from shared.keys import Keys
from shared.messages import JointCommand
from tests.conftest import eventually, free_port, start_router, stop


def test_connects_when_the_router_appears_and_survives_its_restart():
    port = free_port()
    settings = BusSettings(connect=[f"tcp/127.0.0.1:{port}"])
    got: list[JointCommand] = []
    seen = threading.Event()

    def on_connect(session, stack):
        stack.enter_context(Subscriber(session, "ew2dtest/conn/cmd", JointCommand,
                                       lambda m, k: (got.append(m), seen.set())))

    with BusConnection(settings, Keys(), service="conntest", instance="c1", on_connect=on_connect,
                       backoff_max_s=0.5) as bus:
        eventually(lambda: bus.attempts >= 2, 10, "retries while no router listens")
        assert bus.state == "connecting" and bus.session is None and "Unable to connect" in bus.last_error
        router = start_router(port)
        try:
            eventually(lambda: bus.state == "connected", 15, "connected once the router is up")
            with open_session(settings) as other:
                assert ("conntest", "c1") in eventually(lambda: alive_services(other, Keys(), 0.5), 5, "token")
                pub = Publisher(other, "ew2dtest/conn/cmd", JointCommand)
                cmd = JointCommand.create(robot_id="r0", q_target=np.zeros(24))
                eventually(lambda: pub.put(cmd) and seen.wait(0.1), 10, "first message through the router")
        finally:
            stop(router)
        eventually(lambda: bus.state == "connecting", 15, "connecting again while the router is down")
        router = start_router(port)
        try:
            eventually(lambda: bus.state == "connected", 20, "reconnected after the router restart")
            seen.clear()
            with open_session(settings) as other:
                pub = Publisher(other, "ew2dtest/conn/cmd", JointCommand)
                cmd = JointCommand.create(robot_id="r1", q_target=np.zeros(24))
                eventually(lambda: pub.put(cmd) and seen.wait(0.1), 10, "messages flow after the restart")
            assert got[-1].robot_id == "r1"
        finally:
            stop(router)
    assert bus.session is None  # closed


def test_close_while_still_connecting_returns_promptly():
    bus = BusConnection(BusSettings(connect=[f"tcp/127.0.0.1:{free_port()}"]), Keys(), service="conntest",
                        instance="c2").start()
    eventually(lambda: bus.attempts >= 1, 10, "a first attempt")
    bus.close()
    assert bus.state == "connecting" and not bus._thread.is_alive()
