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
