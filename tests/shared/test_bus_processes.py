"""Two OS processes exchange every message type over real zenoh: peer-to-peer on 127.0.0.1 (multicast off) and
through the embedded router. A subscriber fed malformed payloads drops and counts them and keeps working."""

from __future__ import annotations

import threading

import pytest

from shared import codec
from shared.bus import (
    BusSettings, EmbeddedRouter, Subscriber, alive_services, open_session, request, watch_alive,
)
from shared.bus.query import QueryError
from shared.keys import Keys
from tests.conftest import eventually, free_port, spawn, stop, wait_line
from tests.shared.payloads import assert_same, bad_payloads, example_messages, oversize_payload

MAX_PAYLOAD = 50_000


def _echo(session, msg, timeout=10.0):
    """Publish ``msg`` to the peer until its echo comes back; return the echoed message."""
    name = type(msg).__name__
    got: list = []
    done = threading.Event()
    sub = Subscriber(session, f"ew2dtest/out/{name}", type(msg), lambda m, k: (got.append(m), done.set()))
    pub = session.declare_publisher(f"ew2dtest/in/{name}")
    payload = codec.encode(msg, image_format="raw")
    try:
        eventually(lambda: pub.put(payload) or done.wait(0.2), timeout, f"the echo of {name}")
    finally:
        sub.close()
        pub.undeclare()
    return got[0]


def _wait_alive(session, instance, timeout=10.0):
    eventually(lambda: ("bus_peer", instance) in alive_services(session, Keys(), timeout=0.5), timeout,
               f"liveliness token of bus_peer/{instance}")


def _exchange_all_and_bad(session):
    for msg in example_messages():
        assert_same(msg, _echo(session, msg))
    bad = [p for _, p, _ in bad_payloads()] + [oversize_payload(MAX_PAYLOAD)]
    for p in bad:
        session.put("ew2dtest/in/ActionChunk", p)
    good = example_messages(seed=3)[1]
    assert_same(good, _echo(session, good))  # still working after the bad ones
    stats = request(session, "ew2dtest/stats", {}, timeout=5.0)["ActionChunk"]
    assert stats["rejected"] == len(bad), stats
    assert stats["received"] >= 2 and stats["callback_errors"] == 0
    assert "larger than the limit" in stats["last_error"]  # the oversize one came last


def _peer_exchange(session, mode: str, endpoint: str, instance: str) -> None:
    """Start the echo peer (``mode``, connecting to ``endpoint``) and run the whole exchange with it."""
    peer = spawn("tests.shared.bus_peer", "--mode", mode, "--connect", endpoint,
                 "--max-payload", str(MAX_PAYLOAD), "--instance", instance)
    try:
        wait_line(peer, "READY")
        _wait_alive(session, instance)
        _exchange_all_and_bad(session)
    finally:
        stop(peer)


def test_two_processes_peer_to_peer_on_loopback():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(BusSettings(mode="peer", listen=[endpoint], connect=[], multicast=False)) as session:
        _peer_exchange(session, "peer", endpoint, "p2p")


def test_two_processes_through_the_embedded_router_process():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = spawn("shared.bus", "--listen", endpoint)
    try:
        wait_line(router, "READY")
        with open_session(BusSettings(mode="client", connect=[endpoint], multicast=False)) as session:
            _peer_exchange(session, "client", endpoint, "viarouter")
    finally:
        stop(router)


def test_liveliness_reports_a_killed_process_gone_and_queries_time_out_cleanly():
    port = free_port()
    with EmbeddedRouter([f"tcp/127.0.0.1:{port}"]):
        settings = BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], multicast=False)
        with open_session(settings) as session:
            events: list[tuple[str, str, bool]] = []
            watcher = watch_alive(session, Keys(), lambda s, i, up: events.append((s, i, up)))
            peer = spawn("tests.shared.bus_peer", "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}",
                         "--instance", "doomed")
            try:
                wait_line(peer, "READY")
                _wait_alive(session, "doomed")
            finally:
                peer.kill()  # also when the checks above fail: no stray process
                peer.wait()
            try:
                eventually(lambda: ("bus_peer", "doomed", False) in events, 15, "the killed peer's token gone")
            finally:
                watcher.undeclare()
            assert ("bus_peer", "doomed", True) in events and ("bus_peer", "doomed", False) in events
            assert ("bus_peer", "doomed") not in alive_services(session, Keys(), timeout=0.5)
            with pytest.raises(QueryError, match="no reply"):
                request(session, "ew2dtest/stats", {}, timeout=0.5)
