"""The flow-matching start noise scale (``noise_scale``): model, served policy, service settings, evaluator key."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from services.inference.policy import LocalModelPolicy
from services.inference.settings import InferenceSettings
from tests.inference.helpers import make_obs
from training.eval.journal import options_settings
from training.eval.lockstep import LockstepOptions
from training.eval.services import ServicesOptions
from training.policy import PolicyModel, get_config
from training.policy.model import check_noise_scale


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return PolicyModel(get_config("test-tiny")).eval()


def _batch(cfg, b=1):
    g = torch.Generator().manual_seed(3)
    return {"images": {c: torch.randint(0, 255, (b, 48, 64, 3), dtype=torch.uint8, generator=g) for c in cfg.cameras},
            "q": torch.zeros(b, 24), "instruction": ["open the box"] * b}


def test_the_start_noise_is_scaled(model):
    batch = _batch(model.config)
    noise = torch.randn(1, 50, 24, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        half = model.sample(batch, 4, noise=noise, noise_scale=0.5)
        assert torch.equal(half, model.sample(batch, 4, noise=noise * 0.5))
        zero = model.sample(batch, 4, noise=noise, noise_scale=0.0)
        # at 0 the draw does not matter: every chunk starts from the noise's mean, zeros
        assert torch.equal(zero, model.sample(batch, 4, generator=torch.Generator().manual_seed(9), noise_scale=0.0))
        assert torch.equal(zero, model.sample(batch, 4, noise=torch.zeros(1, 50, 24)))
        assert not torch.equal(zero, model.sample(batch, 4, noise=noise))


@pytest.mark.parametrize("bad", [-0.1, 10.5, float("nan"), float("inf"), True, "1"])
def test_bad_noise_scales_are_refused_by_name(model, bad):
    with pytest.raises(ValueError, match="noise_scale"):
        check_noise_scale(bad)
    with pytest.raises(ValueError, match="noise_scale"):
        LocalModelPolicy(model, policy_id="x", trained=False, noise_scale=bad)
    with pytest.raises(ValueError, match="noise_scale"):
        LockstepOptions(noise_scale=bad)


def test_the_served_policy_reports_and_applies_it(model):
    cfg = get_config("cpu-small")
    torch.manual_seed(0)
    m = PolicyModel(cfg).eval()
    det = LocalModelPolicy(m, policy_id="det", trained=False, seed=0, noise_scale=0.0)
    other_seed = LocalModelPolicy(m, policy_id="det", trained=False, seed=7, noise_scale=0.0)
    assert det.metadata["noise_scale"] == 0.0
    obs = make_obs(seed=1)
    a = det.infer(obs).actions
    assert np.array_equal(a, other_seed.infer(obs).actions)  # no noise left for the seed to change
    noisy = LocalModelPolicy(m, policy_id="n", trained=False, seed=0)
    assert noisy.metadata["noise_scale"] == 1.0 and not np.array_equal(a, noisy.infer(obs).actions)


def test_service_settings_and_flag():
    assert InferenceSettings().noise_scale == 1.0
    from services.inference.__main__ import build_settings
    assert build_settings(["--noise-scale", "0.25", "--checkpoint", "none"]).noise_scale == 0.25
    with pytest.raises(SystemExit):
        build_settings(["--noise-scale", "-1", "--checkpoint", "none"])


def test_the_journal_key_has_it_only_off_its_default():
    assert "noise_scale" not in options_settings(LockstepOptions())  # journals written before it still match
    assert options_settings(LockstepOptions(noise_scale=0.0))["noise_scale"] == 0.0
    assert options_settings(LockstepOptions(noise_scale=0.0)) != options_settings(LockstepOptions())
    assert options_settings(ServicesOptions(noise_scale=0.5))["noise_scale"] == 0.5
    assert "noise_scale" not in options_settings(ServicesOptions())


def test_the_eval_cli_takes_it_and_refuses_it_for_the_expert(capsys):
    from training.eval.__main__ import main, parser
    assert parser().parse_args(["--expert", "--noise-scale", "0"]).noise_scale == 0.0
    assert parser().parse_args(["--expert"]).noise_scale == 1.0
    with pytest.raises(SystemExit):
        main(["--expert", "--noise-scale", "0.5"])
    assert "--noise-scale: the scripted expert" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--expert", "--noise-scale", "nan"])
    assert "--noise-scale: must be in [0, 10]" in capsys.readouterr().err
