"""PolicyModel: chunk shape/dtype, seeded determinism, the prefix cache, normalisation, learning, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from training.policy import (
    CheckpointError, NormStats, PolicyModel, config_names, get_config, load_checkpoint, save_checkpoint,
)
from training.policy.checkpoint import read_metadata

TINY = get_config("test-tiny")


def batch(b=2, hw=(60, 80), seed=0, cams=TINY.cameras):
    g = torch.Generator().manual_seed(seed)
    return {"images": {c: torch.randint(0, 256, (b, *hw, 3), generator=g, dtype=torch.uint8) for c in cams},
            "q": torch.randn(b, 24, generator=g) * 0.1, "instruction": ["pick the cup", "open the box"][:b] * (b // 2 or 1),
            "actions": torch.randn(b, TINY.horizon, 24, generator=g) * 0.1}


def model(seed=0, cfg=TINY):
    torch.manual_seed(seed)
    return PolicyModel(cfg).eval()


def test_registry_lists_names_on_unknown():
    assert {"cpu-small", "gpu-base"} <= set(config_names())
    with pytest.raises(KeyError, match="cpu-small"):
        get_config("nope")


def test_chunk_shape_dtype_and_seeded_determinism():
    m, b = model(), batch()
    with torch.inference_mode():
        a1 = m.sample(b, generator=torch.Generator().manual_seed(7))
        a2 = m.sample(b, generator=torch.Generator().manual_seed(7))
        a3 = m.sample(b, generator=torch.Generator().manual_seed(8))
    assert a1.shape == (2, 50, 24) and a1.dtype == torch.float32
    assert torch.equal(a1, a2)
    assert not torch.allclose(a1, a3)
    assert torch.isfinite(a1).all()


def test_default_model_chunk_shape():
    m = model(cfg=get_config("cpu-small"))
    with torch.inference_mode():
        a = m.sample(batch(1, hw=(240, 320)), generator=torch.Generator().manual_seed(0))
    assert a.shape == (1, 50, 24) and a.dtype == torch.float32


def test_prefix_cache_matches_full_masked_attention():
    """Cached-prefix attention == one pass over [prefix, actions] with prefix tokens blind to actions."""
    m, b = model(), batch(1)
    cache = m.encode_prefix(b)
    x = torch.randn(1, 50, 24)
    t = torch.tensor([0.3])
    with torch.inference_mode():
        v_cached = m.velocity(x, t, cache)
        # reference: rebuild the prefix tokens and run every block on the full sequence with a block mask
        cams = [b["images"][c] for c in m.config.cameras]
        q = (b["q"] - m.q_mean) / m.q_std
        p = torch.cat([m.images(cams), m.instruction(b["instruction"], m.device), m.state(q)], 1)
        from training.policy.encoders import sinusoidal_time_embedding

        a = m.action_in(x)
        temb = sinusoidal_time_embedding(t, m.config.width, m.config.time_min_period, m.config.time_max_period)
        h = m.time_mix(torch.cat([a, temb[:, None].expand_as(a)], -1)) + m.action_pos
        seq = torch.cat([p, h], 1)
        n_p = p.shape[1]
        allow = torch.ones(seq.shape[1], seq.shape[1], dtype=torch.bool)
        allow[:n_p, n_p:] = False
        for blk in m.blocks:
            qq, k, v = blk._split(seq)
            seq = blk._finish(seq, F.scaled_dot_product_attention(qq, k, v, attn_mask=allow))
        v_ref = m.action_out(m.norm_out(seq[:, n_p:]))
    assert torch.allclose(v_cached, v_ref, atol=1e-5)


def test_missing_camera_is_a_clear_error():
    b = batch(1)
    del b["images"]["wrist_left"]
    with pytest.raises(KeyError, match="wrist_left"):
        model().sample(b)


def test_stats_map_outputs_to_robot_units():
    m = model()
    b = batch(1)
    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    with torch.inference_mode():
        base = m.sample(b, generator=g())
        s = m.stats()
        # shift the action mean by +1 and the q stats so that the normalised q the network sees is unchanged
        m.set_stats(NormStats(s.q_mean, s.q_std, s.action_mean + 1.0, s.action_std))
        shifted = m.sample(b, generator=g())
    assert torch.allclose(shifted, base + 1.0, atol=1e-5)


def test_loss_decreases_when_overfitting_one_batch():
    torch.manual_seed(0)
    m = PolicyModel(TINY).train()
    b = batch(2)
    opt = torch.optim.AdamW(m.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(60):
        loss = m.loss(b, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])


def test_loss_respects_pad_mask():
    """model.loss == flow_matching_loss over the unpadded steps, with the same noise and times replayed."""
    from training.policy.flow import flow_interpolate, flow_matching_loss, sample_flow_time

    m, b = model(), batch(2)
    b["action_is_pad"] = torch.zeros(2, 50, dtype=torch.bool)
    b["action_is_pad"][:, 25:] = True
    got = m.loss(b, generator=torch.Generator().manual_seed(1))
    g = torch.Generator().manual_seed(1)
    x1 = (b["actions"] - m.action_mean) / m.action_std
    x0 = torch.randn(x1.shape, generator=g)
    t = sample_flow_time(2, *m.config.time_beta, generator=g)
    v = m.velocity(flow_interpolate(x0, x1, t), t, m.encode_prefix(b))
    want = flow_matching_loss(v[:, :25], x0[:, :25], x1[:, :25])
    assert got.item() == pytest.approx(want.item(), rel=1e-5)
    assert got.item() != pytest.approx(flow_matching_loss(v, x0, x1).item(), rel=1e-3)


def test_checkpoint_roundtrip_same_outputs(tmp_path):
    m, b = model(seed=3), batch(1)
    stats = NormStats.from_data(np.random.default_rng(0).normal(size=(100, 24)),
                                np.random.default_rng(1).normal(size=(100, 50, 24)))
    path = save_checkpoint(tmp_path / "p.safetensors", m, stats, {"step": 12, "trained": True})
    ckpt = load_checkpoint(path, "cpu")
    assert ckpt.config == m.config and ckpt.extra == {"step": 12, "trained": True}
    np.testing.assert_array_equal(ckpt.stats.action_std, stats.action_std)
    with torch.inference_mode():
        a = m.sample(b, generator=torch.Generator().manual_seed(0))
        c = ckpt.model.sample(b, generator=torch.Generator().manual_seed(0))
    assert torch.equal(a, c)
    assert read_metadata(path)["format"] == "ew2d.policy/1"
    assert not list(tmp_path.glob(".*tmp"))  # the atomic write left no temporary file


def test_bad_checkpoints_are_rejected(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a safetensors file at all")
    with pytest.raises(CheckpointError, match="safetensors"):
        load_checkpoint(junk)
    # weights of one config under the metadata of another
    from safetensors.torch import save_file

    wrong = tmp_path / "wrong.safetensors"
    save_file({k: v.contiguous() for k, v in model().state_dict().items()}, str(wrong),
              metadata={"format": "ew2d.policy/1", "config": get_config("cpu-small").to_json(), "extra": "{}"})
    with pytest.raises(CheckpointError, match="do not match"):
        load_checkpoint(wrong)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_runs_on_cuda():
    m = model().cuda()
    a = m.sample(batch(1), generator=torch.Generator("cuda").manual_seed(0))
    assert a.device.type == "cuda" and a.shape == (1, 50, 24)


def test_gpu_config_builds_and_samples_on_this_device():
    cfg = get_config("gpu-base")
    m = model(cfg=cfg).to("cuda" if torch.cuda.is_available() else "cpu")
    assert m.num_parameters() > 10 * PolicyModel(get_config("cpu-small")).num_parameters()
    with torch.inference_mode():
        a = m.sample(batch(1, hw=(240, 320)), num_steps=1, generator=torch.Generator(m.device).manual_seed(0))
    assert a.shape == (1, 50, 24) and torch.isfinite(a).all()
