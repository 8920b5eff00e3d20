"""With an API key configured, every route of the four HTTP services needs it, found by enumerating the apps'
routes (a new route without the key fails here): each HTTP route and method answers 401 with a ``detail`` without
the key and with a wrong one, and not 401 with the right one; each websocket refuses its handshake; only /healthz
and /metrics stay open. The OpenAPI schema and docs pages are not served when a key is set. Every service binds
HTTP to 127.0.0.1 by default."""

from __future__ import annotations

import re

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute, iter_route_contexts
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from services.alignment.settings import AlignmentSettings
from services.inference.settings import InferenceSettings
from services.robot_sim.settings import RobotSimSettings
from services.teleop.settings import TeleopSettings
from tests.security.apps import PUBLIC, SERVICES, WEBSOCKETS, build

KEY = "s3cret-key"
GOOD = {"Authorization": f"Api-Key {KEY}"}


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "x", path)


def _routes(app) -> list[tuple[str, str, set[str]]]:
    """(kind, path, methods) of every route the app serves, routers included: kind "http", "websocket", or the
    route's class name for anything else (a Mount, a plain Starlette route such as the docs pages)."""
    out = []
    for ctx in iter_route_contexts(app.routes):
        route = ctx.original_route
        kind = ("http" if isinstance(route, APIRoute) else "websocket" if isinstance(route, APIWebSocketRoute)
                else type(route).__name__)
        out.append((kind, ctx.path, set(ctx.methods or ())))
    return out


@pytest.fixture(scope="module", params=SERVICES)
def service(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp(request.param)
    return request.param, build(request.param, folder, KEY)


def test_every_http_route_needs_the_key(service):
    name, app = service
    checked = 0
    with TestClient(app) as client:
        for kind, path, methods in _routes(app):
            if kind != "http" or path in PUBLIC:
                continue
            for method in sorted(methods - {"HEAD", "OPTIONS"}):
                url = _concrete(path)
                for headers in ({}, {"Authorization": "Api-Key wrong"}, {"Authorization": "Basic " + KEY}):
                    r = client.request(method, url, headers=headers)
                    assert r.status_code == 401, f"{name} {method} {url} with {headers}: {r.status_code} {r.text}"
                    assert r.json()["detail"].startswith("authorization:"), r.text
                r = client.request(method, url, headers=GOOD)
                assert r.status_code != 401, f"{name} {method} {url}: the right key refused: {r.text}"
                checked += 1
    assert checked >= 1, f"{name}: no authenticated route found"


def test_only_health_metrics_and_the_websockets_are_outside_the_key(service):
    name, app = service
    open_paths, sockets, other = set(), set(), []
    for kind, path, _ in _routes(app):
        if kind == "http":
            if path in PUBLIC:
                open_paths.add(path)
        elif kind == "websocket":
            sockets.add(path)
        else:  # nothing the key dependency would cover
            other.append(f"{kind} {path}")
    assert other == [], f"{name}: routes outside the API-key dependency: {other}"
    assert open_paths <= PUBLIC and "/healthz" in open_paths
    assert sockets == WEBSOCKETS.get(name, set()), f"{name}: websockets {sockets}"
    with TestClient(app) as client:
        assert client.get("/healthz").status_code == 200
        for path in ("/openapi.json", "/docs", "/redoc"):
            assert client.get(path).status_code == 404, f"{name}: {path} served with a key configured"


def test_every_websocket_refuses_a_handshake_without_the_key(service):
    name, app = service
    with TestClient(app) as client:
        for path in sorted(WEBSOCKETS.get(name, ())):
            for headers in ({}, {"Authorization": "Bearer wrong"}):
                with pytest.raises(WebSocketDisconnect) as e:
                    with client.websocket_connect(path, headers=headers) as ws:
                        ws.receive()
                assert e.value.code == 1008, f"{name} {path}: closed with {e.value.code}"
            with client.websocket_connect(path, headers=GOOD):
                pass  # the right key opens it


def test_without_a_key_the_schema_is_served(tmp_path):
    with TestClient(build("robot_sim", tmp_path, None)) as client:
        assert client.get("/openapi.json").json()["paths"]["/v1/status"]


@pytest.mark.parametrize("settings", [InferenceSettings, AlignmentSettings, RobotSimSettings, TeleopSettings])
def test_http_binds_loopback_and_needs_no_key_by_default(settings, monkeypatch):
    prefix = settings.model_config["env_prefix"]
    for var in ("HOST", "API_KEY"):
        monkeypatch.delenv(prefix + var, raising=False)
    s = settings()
    assert settings.model_fields["host"].default == "127.0.0.1" and s.host == "127.0.0.1"
    assert settings.model_fields["api_key"].default is None
