"""services.kit: the pre-bound listening socket and the API-key dependency on a real FastAPI app."""

from __future__ import annotations

import socket

import pytest
from fastapi import APIRouter, Depends, FastAPI
from fastapi.testclient import TestClient

from services.kit import api_key_dependency, bind_socket


def test_bound_socket_is_tcp_so_asyncio_sets_nodelay_on_accepted_connections():
    # asyncio's transports enable TCP_NODELAY only for sockets whose proto is IPPROTO_TCP; with proto 0 every small
    # HTTP response waited ~40 ms for a delayed ACK
    sock = bind_socket("127.0.0.1", 0)
    try:
        assert sock.proto == socket.IPPROTO_TCP and sock.getsockname()[1] > 0
    finally:
        sock.close()


def test_binding_a_taken_port_names_the_address():
    sock = bind_socket("127.0.0.1", 0)
    try:
        port = sock.getsockname()[1]
        with pytest.raises(OSError, match=f"cannot bind HTTP on 127.0.0.1:{port}"):
            bind_socket("127.0.0.1", port).close()
    finally:
        sock.close()


def test_router_level_api_key():
    app = FastAPI()
    v1 = APIRouter(prefix="/v1", dependencies=[Depends(api_key_dependency("k"))])
    v1.add_api_route("/x", lambda: {"ok": True})
    app.include_router(v1)
    app.add_api_route("/healthz", lambda: {"status": "ok"})
    c = TestClient(app)
    assert c.get("/healthz").status_code == 200
    r = c.get("/v1/x")
    assert r.status_code == 401 and r.json()["detail"].startswith("authorization:")
    assert c.get("/v1/x", headers={"authorization": "Api-Key k"}).json() == {"ok": True}
    assert c.get("/v1/x", headers={"authorization": "Bearer k"}).status_code == 200
