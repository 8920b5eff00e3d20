"""A real alignment server process (python -m services.alignment, uvicorn on a free 127.0.0.1 port) over HTTP."""

import time

import httpx
import numpy as np
import pytest

from tests.alignment.helpers import make_checkpoint, png, scene
from tests.conftest import eventually, free_port, router_env, spawn, stop, wait_line


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    models = tmp_path_factory.mktemp("models")
    make_checkpoint(models / "geo-a.safetensors", seed=0)
    make_checkpoint(models / "geo-b.safetensors", seed=1, tasks=("only",))
    port = free_port()
    # flags and env together: the port and device by flag, the model folder and the checkpoint names by env
    proc = spawn("services.alignment", "--port", str(port), "--device", "cpu", "--no-zenoh",
                 env={"EW2D_ALIGN_MODEL_DIR": str(models), "EW2D_ALIGN_CHECKPOINT": "geo-a,geo-b",
                      "EW2D_ALIGN_TORCH_THREADS": "1"})
    try:
        line = wait_line(proc, "READY")
        assert line.strip() == f"READY http://127.0.0.1:{port}"
        yield f"http://127.0.0.1:{port}", proc
    finally:
        stop(proc)


def test_models_homography_align_over_http(server):
    url, proc = server
    with httpx.Client(base_url=url, timeout=30) as c:
        health = c.get("/healthz").json()
        assert health["models"] == ["geo-a", "geo-b"] and health["bus"] == "disabled"
        assert [m["id"] for m in c.get("/v1/models").json()["models"]] == ["geo-a", "geo-b"]
        ego = scene(120, 160, 3)
        r = c.post("/v1/homography", files={"image": ("e.png", png(ego), "image/png")}, data={"model": "geo-b"})
        assert r.status_code == 200, r.text
        b = r.json()
        assert b["model_id"] == "geo-b" and b["robot_view"] == "reference:only"
        assert np.array(b["ego_to_robot"]).shape == (3, 3)
        r = c.post("/v1/align", files={"image": ("e.png", png(ego), "image/png")},
                   data={"task": "task0", "format": "jpeg"})
        assert r.status_code == 200 and r.content[:2] == b"\xff\xd8"
        assert "ew2d_align_requests_total" in c.get("/metrics").text


def test_bad_requests_do_not_kill_the_server(server):
    url, proc = server
    with httpx.Client(base_url=url, timeout=30) as c:
        cases = [
            c.post("/v1/homography", files={"image": ("x.png", b"\x89PNG garbage", "image/png")},
                   data={"task": "task0"}),
            c.post("/v1/homography", content=b"{}", headers={"content-type": "application/json"}),
            c.post("/v1/homography", files={"image": ("e.png", png(scene(64, 64)), "image/png")},
                   data={"model": "ghost"}),
            c.post("/v1/align", files={"image": ("e.png", png(scene(64, 64)), "image/png")}, data={"task": "zzz"}),
            c.post("/v1/homography", content=b"x" * (33 << 20),
                   headers={"content-type": "multipart/form-data; boundary=abc"}),
            c.get("/v1/nothing-here"),
        ]
        assert [r.status_code for r in cases] == [422, 415, 404, 422, 413, 404]
        assert all(isinstance(r.json()["detail"], str) for r in cases)
        assert c.get("/healthz").status_code == 200
    assert proc.poll() is None


def test_serves_before_the_router_exists_then_joins_it_and_exits_cleanly():
    """HTTP answers with no router ("bus": "connecting"); the router starts 5 s later; the service connects in the
    background (liveliness token visible, "connected"); SIGTERM withdraws the token and exits 0."""
    from shared.bus import BusSettings, alive_services, open_session
    from shared.keys import Keys

    bus_port, http_port = free_port(), free_port()
    env = {**router_env(bus_port), "EW2D_ALIGN_INSTANCE": "geo-test"}
    proc = spawn("services.alignment", "--port", str(http_port), "--device", "cpu", env=env)
    router = None
    try:
        wait_line(proc, "READY")
        with httpx.Client(base_url=f"http://127.0.0.1:{http_port}", timeout=10) as c:
            assert c.get("/healthz").json()["bus"] == "connecting"
            time.sleep(5.0)  # the scenario under test: the router appears 5 s after the service
            assert c.get("/healthz").json()["bus"] == "connecting"
            router = spawn("shared.bus", "--listen", f"tcp/127.0.0.1:{bus_port}")
            wait_line(router, "READY")
            eventually(lambda: c.get("/healthz").json()["bus"] == "connected", 20, "alignment joins the router")
        with open_session(BusSettings(connect=[f"tcp/127.0.0.1:{bus_port}"])) as session:
            eventually(lambda: ("alignment", "geo-test") in alive_services(session, Keys(), timeout=1.0), 10,
                       "liveliness token of alignment/geo-test")
            proc.terminate()
            assert proc.wait(15) == 0
            assert ("alignment", "geo-test") not in alive_services(session, Keys(), timeout=1.0)
    finally:
        stop(proc)
        if router is not None:
            stop(router)
