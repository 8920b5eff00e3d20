"""Predictors and cascade as Appendix A describes them (the refinement step of paper eq. (3) by hand); the fused
inference path equals eager."""

import pytest
import torch

from training.geoformer.config import GeoFormerConfig, get_config
from training.geoformer.critic import Critic
from training.geoformer.fused import FusedCascade
from training.geoformer.model import GeoFormer, Predictor, same_size


def test_paper_architecture_shapes_and_init():
    cfg = get_config("paper")
    torch.manual_seed(0)
    pred = Predictor(cfg)
    assert [c.out_channels for c in pred.convs] == [32, 64, 128, 256, 512]
    assert [c.in_channels for c in pred.convs] == [6, 38, 70, 134, 262]  # pooled 6-ch input at every scale
    assert all(c.kernel_size == (4, 4) and c.stride == (2, 2) for c in pred.convs)
    # TF SAME: 240x320 -> 120x160 -> 60x80 -> 30x40 -> 15x20 -> 8x10
    assert (same_size(240, 5), same_size(320, 5)) == (8, 10)
    assert pred.fc.in_features == 518 * 8 * 10 and pred.fc.out_features == 256
    assert pred.head.out_features == 8
    w = torch.cat([m.weight.flatten() for m in pred.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))])
    assert w.std().item() == pytest.approx(0.02, rel=0.02) and abs(w.mean().item()) < 1e-3
    biases = [m.bias.detach() for m in pred.modules() if getattr(m, "bias", None) is not None]
    assert biases and all(float(b.abs().max()) == 0.0 for b in biases)
    assert not any(isinstance(m, (torch.nn.BatchNorm2d, torch.nn.GroupNorm, torch.nn.LayerNorm))
                   for m in pred.modules())


def test_critic_architecture():
    cfg = get_config("paper")
    critic = Critic(cfg)
    assert [c.kernel_size for c in critic.convs] == [(4, 4)] * 5
    assert critic.score_map.kernel_size == (3, 3) and critic.score_map.out_channels == 1
    w = torch.cat([c.weight.flatten() for c in critic.convs])
    assert w.std().item() == pytest.approx(0.01, rel=0.03)
    out = critic(torch.rand(2, 3, 240, 320))
    assert out.shape == (2, 1, 8, 10)
    assert critic.score(torch.rand(2, 3, 240, 320)).shape == (2,)


def test_eq3_refinement_step_by_hand():
    """G_n with zero weights outputs its head bias b_n: Delta p_1 = b_1 = a one-pixel shift, so G_2 sees the robot
    image moved by one pixel (eq. (2)), and p_N = b_1 + b_2."""
    cfg = get_config("tiny")
    model = GeoFormer(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        model.predictors[0].head.bias[0] = 2 / (cfg.width - 1)  # p1: x translation, normalized units
        model.predictors[1].head.bias[7] = 0.25
    seen = []
    model.predictors[1].register_forward_hook(lambda m, inputs, out: seen.append(inputs[1]))
    ego = torch.rand(1, 3, cfg.height, cfg.width)
    rob = torch.arange(float(cfg.width)).expand(1, 3, cfg.height, cfg.width).contiguous()
    p, deltas = model(ego, rob)
    b1, b2 = torch.zeros(8), torch.zeros(8)
    b1[0], b2[7] = 2 / (cfg.width - 1), 0.25
    assert torch.allclose(deltas[0, 0], b1) and torch.allclose(deltas[1, 0], b2) and not deltas[2:].any()
    assert torch.allclose(p[0], b1 + b2)
    rob_warp = seen[0][0, 0, 0]  # one row of what G_2 saw: columns 1..W-1 of the robot image, then 0
    assert torch.allclose(rob_warp, torch.cat([torch.arange(1.0, cfg.width), torch.zeros(1)]), atol=1e-3)
    assert torch.allclose(model.refinement_step(1, ego, rob, b1[None]), b2[None])


def test_cascade_has_independent_predictors_and_sums_residuals():
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = GeoFormer(cfg)
    assert len(model.predictors) == 5
    assert not torch.equal(model.predictors[0].fc.weight, model.predictors[1].fc.weight)
    ego, rob = torch.rand(3, 3, 48, 64), torch.rand(3, 3, 48, 64)
    p0 = torch.randn(3, 8) * 0.1
    p, deltas = model(ego, rob, p0)
    assert deltas.shape == (5, 3, 8)
    assert torch.allclose(p, p0 + deltas.sum(0), atol=1e-6)
    with pytest.raises(ValueError, match="GeoFormer wants"):
        model(torch.rand(1, 3, 40, 64), torch.rand(1, 3, 40, 64))


# The stated tolerance of the fused path: max |p_fused - p_eager| < 1e-4 (measured ~5e-6 at the paper config; the
# lean warp samples within ~2e-5 of kornia's, each conv is an image conv + a feature conv summed: float rounding only).
FUSED_TOLERANCE = 1e-4


@pytest.mark.parametrize("name,batch,micro", [("tiny", 3, 8), ("tiny", 5, 2), ("paper", 1, 8), ("paper", 2, 8)])
def test_fused_inference_equals_eager(name, batch, micro):
    cfg = get_config(name)
    torch.manual_seed(1)
    eager = GeoFormer(cfg).eval()
    twin = GeoFormer(cfg).eval()
    twin.load_state_dict(eager.state_dict())
    fused = FusedCascade(twin, micro_batch=micro)
    ego, rob = torch.rand(batch, 3, cfg.height, cfg.width), torch.rand(batch, 3, cfg.height, cfg.width)
    with torch.no_grad():
        ref = eager(ego, rob)[0]
    assert (fused(ego, rob) - ref).abs().max().item() < FUSED_TOLERANCE
    assert (fused(ego[:1], rob[:1]) - ref[:1]).abs().max().item() < FUSED_TOLERANCE  # the one-frame FC path
    assert ref.abs().max().item() > 1e-2  # a non-trivial output, so the comparison means something


def test_fused_cascade_leaves_the_model_and_its_parameter_names_alone():
    """Checkpoints keep loading: the fused form renames nothing, and the eager model it wraps still computes the
    same (its convs only change memory format)."""
    cfg = get_config("tiny")
    torch.manual_seed(2)
    model = GeoFormer(cfg).eval()
    names = list(model.state_dict())
    ego, rob = torch.rand(2, 3, 48, 64), torch.rand(2, 3, 48, 64)
    with torch.no_grad():
        before = model(ego, rob)[0]
        fused = FusedCascade(model)
        assert list(model.state_dict()) == names and list(GeoFormer(cfg).state_dict()) == names
        assert torch.allclose(model(ego, rob)[0], before, atol=1e-6)
        assert torch.allclose(fused(ego, rob), before, atol=FUSED_TOLERANCE)


def test_odd_resolution_config_builds_and_runs():
    cfg = GeoFormerConfig(height=45, width=61, widths=(4, 4, 8, 8, 8), fc_dim=8)
    model = GeoFormer(cfg)
    p, _ = model(torch.rand(1, 3, 45, 61), torch.rand(1, 3, 45, 61))
    assert p.shape == (1, 8)
    with pytest.raises(ValueError, match="height/width"):
        GeoFormerConfig(height=16)
    with pytest.raises(KeyError, match="valid"):
        get_config("nope")


def test_fused_fallback_without_onednn_equals_eager():
    """Off oneDNN's float32 CPU path (float64 here, as on CUDA): the image conv + the feature conv, then ReLU."""
    cfg = get_config("tiny")
    torch.manual_seed(3)
    eager = GeoFormer(cfg).double().eval()
    twin = GeoFormer(cfg).double().eval()
    twin.load_state_dict(eager.state_dict())
    ego, rob = torch.rand(3, 3, 48, 64, dtype=torch.float64), torch.rand(3, 3, 48, 64, dtype=torch.float64)
    with torch.no_grad():
        ref = eager(ego, rob)[0]
    assert (FusedCascade(twin)(ego, rob) - ref).abs().max().item() < 1e-9
