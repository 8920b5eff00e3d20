"""The shipped policy is the inference service's default when the checkout has it; 'none' serves a fresh model;
the launcher renders robot_sim at the served policy's training resolution."""

import dataclasses

from services import launcher
from services.inference import settings as inference_settings
from services.inference.__main__ import build_settings
from training.policy import PolicyModel, get_config, save_checkpoint


def test_none_means_a_fresh_model_and_a_path_is_kept():
    assert build_settings(["--checkpoint", "none"]).checkpoint is None
    assert str(build_settings(["--checkpoint", "runs/x.safetensors"]).checkpoint) == "runs/x.safetensors"


def test_the_shipped_file_is_the_default_when_present(tmp_path, monkeypatch):
    shipped = tmp_path / "policy-default.safetensors"
    monkeypatch.setattr(inference_settings, "DEFAULT_POLICY", shipped)
    assert inference_settings.default_checkpoint() is None
    shipped.write_bytes(b"x")
    assert inference_settings.default_checkpoint() == shipped


def test_launcher_sets_robot_sim_to_the_policy_resolution(tmp_path):
    cfg = dataclasses.replace(get_config("test-tiny"), camera_hw=(96, 128))
    path = save_checkpoint(tmp_path / "p.safetensors", PolicyModel(cfg))
    env = launcher.policy_camera_env({"EW2D_INFER_CHECKPOINT": str(path)})
    assert env == {"EW2D_ROBOT_IMAGE_HEIGHT": "96", "EW2D_ROBOT_IMAGE_WIDTH": "128"}
    # an explicit size wins; no checkpoint or an unreadable one leaves the default
    assert launcher.policy_camera_env({"EW2D_INFER_CHECKPOINT": str(path), "EW2D_ROBOT_IMAGE_HEIGHT": "240"}) == {}
    assert launcher.policy_camera_env({"EW2D_INFER_CHECKPOINT": "none"}) == {}
    (tmp_path / "bad.safetensors").write_bytes(b"not a checkpoint")
    assert launcher.policy_camera_env({"EW2D_INFER_CHECKPOINT": str(tmp_path / "bad.safetensors")}) == {}


def test_the_shipped_policy_is_served_by_default(tmp_path):
    """The committed models/policy-default.safetensors: a real server started with no --checkpoint serves it."""
    import json

    import httpx
    import numpy as np

    from tests.conftest import free_port, spawn, stop, wait_line
    from training.policy import load_checkpoint

    assert inference_settings.DEFAULT_POLICY.is_file(), "the shipped policy is missing from models/"
    ck = load_checkpoint(inference_settings.DEFAULT_POLICY)
    assert ck.extra["trained"] is True and ck.model.num_parameters() * 4 < 20 << 20
    h, w = ck.config.camera_hw
    port = free_port()
    server = spawn("services.inference", "--no-zenoh", "--port", str(port), "--ws-port", "0", "--device", "cpu")
    try:
        wait_line(server, "READY", timeout=90)
        health = httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=10).json()
        assert health["trained"] is True
        rng = np.random.default_rng(0)
        body = {"state": ck.stats.q_mean.tolist(), "prompt": "open the box and put the toy on the pad",
                "images": {c: rng.integers(0, 255, (h, w, 3)).tolist() for c in ck.config.cameras}}
        r = httpx.post(f"http://127.0.0.1:{port}/v1/act", json=body, timeout=30)
        assert r.status_code == 200, r.text
        assert np.asarray(json.loads(r.content)["actions"]).shape == (50, 24)
    finally:
        stop(server)
