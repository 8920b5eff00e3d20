"""Spatial-softmax keypoints of the policy's image encoder (config ``keypoints``)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from training.policy.config import PolicyConfig, get_config
from training.policy.encoders import ImageEncoder, spatial_soft_argmax
from training.policy.model import PolicyModel


def test_soft_argmax_of_a_peak_is_its_cell_centre():
    logits = torch.full((1, 2, 3, 4), -1e4)
    logits[0, 0, 2, 1] = 0.0  # row 2 of 3 -> y = 1; column 1 of 4 -> x = -1/3
    logits[0, 1, 0, 3] = 0.0  # row 0 -> y = -1; column 3 -> x = 1
    kp = spatial_soft_argmax(logits)
    assert kp.shape == (1, 2, 2)
    assert torch.allclose(kp[0, 0], torch.tensor([-1 / 3, 1.0]), atol=1e-6)
    assert torch.allclose(kp[0, 1], torch.tensor([1.0, -1.0]), atol=1e-6)


def test_soft_argmax_of_flat_or_two_equal_peaks_is_the_middle():
    assert torch.allclose(spatial_soft_argmax(torch.zeros(1, 1, 5, 6)), torch.zeros(1, 1, 2), atol=1e-6)
    logits = torch.full((1, 1, 3, 3), -1e4)
    logits[0, 0, 0, 0] = logits[0, 0, 0, 2] = 0.0  # (-1, -1) and (1, -1): mean (0, -1)
    assert torch.allclose(spatial_soft_argmax(logits)[0, 0], torch.tensor([0.0, -1.0]), atol=1e-6)


def test_temperature_sharpens_towards_the_argmax():
    logits = torch.tensor([[[[0.0, 1.0]]]])  # x in {-1, 1}; softmax weights e^0, e^1 at T = 1
    w = torch.softmax(torch.tensor([0.0, 1.0]), 0)
    assert torch.allclose(spatial_soft_argmax(logits, 1.0)[0, 0, 0], w[1] - w[0], atol=1e-6)
    assert spatial_soft_argmax(logits, 0.01)[0, 0, 0] > 0.999


def test_prefix_holds_one_keypoint_token_per_camera_and_the_model_trains():
    cfg = dataclasses.replace(get_config("test-tiny"), keypoints=8)
    n_cam, grid = len(cfg.cameras), cfg.tokens_hw[0] * cfg.tokens_hw[1]
    model = PolicyModel(cfg)
    b = 2
    batch = {"images": {c: torch.randint(0, 255, (b, 48, 64, 3), dtype=torch.uint8) for c in cfg.cameras},
             "q": torch.zeros(b, 24), "instruction": ["open the box"] * b, "actions": torch.zeros(b, 50, 24)}
    tokens = model.images([batch["images"][c] for c in cfg.cameras])
    assert tokens.shape == (b, n_cam * (grid + 1), cfg.width)
    loss = model.loss(batch, generator=torch.Generator().manual_seed(0))
    loss.backward()
    assert model.images.kp_logits.weight.grad.abs().sum() > 0  # the keypoints are on the loss's path
    assert model.images.kp_log_temp.grad is not None
    assert model.sample(batch, generator=torch.Generator().manual_seed(0)).shape == (b, 50, 24)


def test_old_configs_have_no_keypoints_and_negative_is_refused():
    assert get_config("cpu-small").keypoints == 0
    assert get_config("cpu-small-kp").keypoints == 32
    assert not hasattr(ImageEncoder(get_config("test-tiny")), "kp_logits")
    cfg = PolicyConfig.from_json(get_config("cpu-small").to_json().replace('"keypoints": 0, ', ""))
    assert cfg.keypoints == 0  # a checkpoint written before the field loads as before
    with pytest.raises(ValueError, match="keypoints"):
        PolicyConfig(keypoints=-1)


def test_model_flag_overrides_the_config_and_not_with_init(capsys):
    from training.train.__main__ import parse

    base = ["--config", "test-tiny-stage3", "--data", "x", "--out", "y"]
    assert parse(base).cfg.model == "test-tiny"
    assert parse(base + ["--model", "cpu-small-kp"]).cfg.model == "cpu-small-kp"
    with pytest.raises(SystemExit):
        parse(base + ["--model", "nope"])
    assert "unknown policy config 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse(base + ["--model", "cpu-small-kp", "--init", "ckpt.safetensors"])
    assert "--init" in capsys.readouterr().err
