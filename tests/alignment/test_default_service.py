"""The model that ships: ``python -m services.alignment`` with no ``--checkpoint`` serves
``models/geoformer-default.safetensors`` (found from the package, not the current directory) through a real uvicorn
process; /v1/models describes it (config, training data, iterations, held-out PSNR, size, sha256).

While the shipped file is absent from the repository, the test stands in a tiny checkpoint of its own, placed as
``<model_dir>/geoformer-default.safetensors`` through EW2D_ALIGN_MODEL_DIR; once the file is committed the same test
serves the shipped file itself, from a foreign working directory with no model setting at all.
"""

import hashlib
import os
import subprocess
import sys

import httpx
import numpy as np
import pytest
import torch

from services.alignment.engine import DEFAULT_MODEL, REPO_MODELS
from services.alignment.settings import AlignmentSettings
from tests.alignment.helpers import png, scene
from training.geoformer import checkpoint as ckpt
from training.geoformer.config import get_config
from training.geoformer.model import GeoFormer
from tests.conftest import REPO, free_port, stop, wait_line

SHIPPED = REPO_MODELS / f"{DEFAULT_MODEL}.safetensors"
STAND_IN_META = {"config_name": "tiny", "training_data": "synthetic pools (test stand-in)", "iterations": 0,
                 "heldout_psnr": None}


def stand_in(path):
    """A tiny untrained model saved the way the shipped one is: config, meta, a reference view for one task."""
    cfg = get_config("tiny")
    torch.manual_seed(0)
    ref = torch.from_numpy(scene(cfg.height, cfg.width, 10)).permute(2, 0, 1).contiguous()
    ckpt.save_model(path, GeoFormer(cfg), meta=STAND_IN_META, references={"pick_place": ref})
    return path


def start(cwd, env: dict | None = None) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "services.alignment", "--port", str(port), "--device", "cpu",
                             "--no-zenoh", "--torch-threads", "1"], cwd=cwd, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})})
    try:
        wait_line(proc, "READY")
    except Exception:
        stop(proc)
        raise
    return proc, f"http://127.0.0.1:{port}"


@pytest.fixture(scope="module")
def default_server(tmp_path_factory):
    """The shipped file when it exists (no model settings, started from a tmp cwd), else a stand-in default."""
    cwd, env = tmp_path_factory.mktemp("elsewhere"), {}
    if SHIPPED.is_file():
        path = SHIPPED
    else:
        models = tmp_path_factory.mktemp("models")
        path = stand_in(models / f"{DEFAULT_MODEL}.safetensors")
        env["EW2D_ALIGN_MODEL_DIR"] = str(models)
    proc, url = start(cwd, env)
    try:
        yield url, path
    finally:
        stop(proc)


def test_settings_default_to_the_shipped_model_found_from_the_package():
    s = AlignmentSettings()
    assert s.checkpoint == [DEFAULT_MODEL]
    assert s.model_dir == REPO / "models" and s.model_dir.is_absolute()
    assert AlignmentSettings(checkpoint="none").checkpoint == [] and AlignmentSettings(checkpoint="").checkpoint == []
    assert AlignmentSettings(checkpoint="a,b").checkpoint == ["a", "b"]


def test_default_model_loads_and_serves_every_route(default_server):
    url, path = default_server
    data = path.read_bytes()
    with httpx.Client(base_url=url, timeout=60) as c:
        body = c.get("/v1/models").json()
        assert body["default"] == DEFAULT_MODEL
        (m,) = body["models"]
        assert m["id"] == DEFAULT_MODEL and m["path"] == str(path.resolve())
        assert m["size_bytes"] == len(data) and m["sha256"] == hashlib.sha256(data).hexdigest()
        for key in ("config_name", "training_data", "iterations", "heldout_psnr", "meta", "input_size"):
            assert key in m
        if path == SHIPPED:  # the deliverable: the shipped model says what it is
            assert m["size_bytes"] <= 20 << 20
            assert m["training_data"] and m["iterations"] and m["heldout_psnr"] is not None
        ego, rob = scene(120, 160, 3), scene(120, 160, 4)
        pair = {"image": ("e.png", png(ego), "image/png"), "robot_image": ("r.png", png(rob), "image/png")}
        r = c.post("/v1/homography", files=pair)
        assert r.status_code == 200, r.text
        assert r.json()["model_id"] == DEFAULT_MODEL and np.array(r.json()["ego_to_robot"]).shape == (3, 3)
        files = [("images", (f"{i}.png", png(scene(120, 160, i)), "image/png")) for i in range(3)]
        r = c.post("/v1/homography/batch", files=files + [("robot_images", ("r.png", png(rob), "image/png"))])
        assert r.status_code == 200, r.text
        assert len(r.json()["results"]) == 3
        r = c.post("/v1/align", files=pair)
        assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
        if m["reference_tasks"]:  # the model's own robot view: an ego frame alone is enough
            r = c.post("/v1/align", files={"image": ("e.png", png(ego), "image/png")},
                       data={"task": m["reference_tasks"][0]})
            assert r.status_code == 200 and r.headers["x-robot-view"].startswith("reference:")


def test_missing_default_or_none_serves_no_model(tmp_path):
    for env in ({"EW2D_ALIGN_MODEL_DIR": str(tmp_path)}, {"EW2D_ALIGN_CHECKPOINT": "none"}):
        proc, url = start(tmp_path, env)
        try:
            with httpx.Client(base_url=url, timeout=30) as c:
                assert c.get("/healthz").json()["models"] == []
                r = c.post("/v1/homography", files={"image": ("e.png", png(scene(64, 64)), "image/png")})
                assert r.status_code == 503 and r.json()["detail"].startswith("model:")
        finally:
            stop(proc)


def test_a_named_checkpoint_that_is_missing_is_an_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "services.alignment", "--no-zenoh", "--port", "0",
                           "--checkpoint", "ghost", "--model-dir", str(tmp_path)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode != 0 and "ghost" in proc.stderr
