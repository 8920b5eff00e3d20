"""LocalModelPolicy and PolicyHost: determinism, shape/dtype, bad observations, swapping, any Policy plugs in."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from services.inference.host import PolicyHost
from services.inference.policy import LocalModelPolicy, ObservationError, Policy, noise_seed
from shared.action_layout import within_limits
from tests.inference.helpers import ScriptedExpert, make_obs
from training.policy import save_checkpoint


@pytest.fixture(scope="module")
def policy():
    return LocalModelPolicy.fresh("cpu-small", seed=0, device="cpu")


def test_chunk_shape_dtype_and_limits(policy):
    chunk = policy.infer(make_obs())
    assert chunk.actions.shape == (50, 24) and chunk.actions.dtype == np.float32
    assert within_limits(chunk.actions)
    assert chunk.robot_id == "r1" and chunk.policy_id == "cpu-small-init-seed0"
    assert policy.metadata["trained"] is False and policy.metadata["num_steps"] == 10


def test_same_observation_same_chunk_and_seed_matters(policy):
    obs = make_obs(seed=1, seq=5)
    a = policy.infer(obs).actions
    assert np.array_equal(a, policy.infer(make_obs(seed=1, seq=9)).actions)  # header differs, content same
    assert not np.array_equal(a, policy.infer(make_obs(seed=1, step=3)).actions)  # new step -> new noise
    other = LocalModelPolicy(policy.model, policy_id="x", trained=False, seed=1)
    assert not np.array_equal(a, other.infer(obs).actions)
    assert noise_seed(0, obs) == noise_seed(0, make_obs(seed=1)) != noise_seed(1, obs)


def test_fresh_models_are_seeded():
    a = LocalModelPolicy.fresh("test-tiny", seed=4, device="cpu")
    b = LocalModelPolicy.fresh("test-tiny", seed=4, device="cpu")
    c = LocalModelPolicy.fresh("test-tiny", seed=5, device="cpu")
    obs = make_obs()
    assert np.array_equal(a.infer(obs).actions, b.infer(obs).actions)
    assert not np.array_equal(a.infer(obs).actions, c.infer(obs).actions)


@pytest.mark.parametrize("kw, field", [
    (dict(cams=("top", "wrist_right")), "images.wrist_left"),
    (dict(hw=(120, 160)), "images.top"),
])
def test_bad_images_name_the_camera(policy, kw, field):
    with pytest.raises(ObservationError) as e:
        policy.infer(make_obs(**kw))
    assert e.value.field == field and field in str(e.value)


@pytest.mark.parametrize("q, match", [(np.zeros(23), "q"), (np.full(24, np.nan), "q")])
def test_bad_state_is_rejected_by_the_schema(q, match):
    with pytest.raises(ValidationError, match=match):
        make_obs(q=q)


def test_checkpoint_policy_matches_the_model_it_came_from(policy, tmp_path):
    path = save_checkpoint(tmp_path / "c.safetensors", policy.model, extra={"policy_id": "run7"})
    loaded = LocalModelPolicy.from_checkpoint(path, device="cpu", seed=0)
    assert loaded.metadata["trained"] is True and loaded.metadata["policy_id"] == "run7"
    obs = make_obs(seed=2)
    assert np.array_equal(loaded.infer(obs).actions, policy.infer(obs).actions)


def test_host_accepts_any_policy_and_swaps(policy):
    expert = ScriptedExpert()
    assert isinstance(expert, Policy) and isinstance(policy, Policy)
    host = PolicyHost(expert, loader=lambda p: policy)
    obs = make_obs()
    chunk, secs = host.act(obs, "test")
    np.testing.assert_allclose(chunk.actions[0], obs.q)
    assert secs >= 0 and expert.calls == 1
    md = host.load("whatever")
    assert md["policy_id"] == "cpu-small-init-seed0" and md["server"]["swaps"] == 1
    assert host.act(obs, "test")[0].policy_id == "cpu-small-init-seed0"
    host.reset()
    text = host.metrics.render().decode()
    assert 'ew2d_inference_requests_total{outcome="ok",transport="test"} 2.0' in text
    with pytest.raises(ObservationError):
        host.act(make_obs(cams=("top",)), "test")
    assert 'outcome="bad_input",transport="test"} 1.0' in host.metrics.render().decode()
