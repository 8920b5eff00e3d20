"""Shared by the evaluation tests: an untrained test-tiny checkpoint whose cameras deliver 48 x 64 (cheap to
render), and one torch thread (the inference service's default; the box is shared)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from training.policy import PolicyModel, get_config, save_checkpoint

CAMERA_HW = (48, 64)


def tiny_checkpoint(path: Path) -> Path:
    cfg = dataclasses.replace(get_config("test-tiny"), camera_hw=CAMERA_HW)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        model = PolicyModel(cfg)
    return save_checkpoint(path, model, extra={"policy_id": "tiny-untrained", "trained": False})


@pytest.fixture
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
