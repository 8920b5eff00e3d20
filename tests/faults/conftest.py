"""One untrained test-tiny checkpoint (48 x 64 cameras) for every fault test."""

import pytest

from tests.training.eval_rig import tiny_checkpoint


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("faults") / "tiny.safetensors")
