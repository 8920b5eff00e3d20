"""Short training runs on tiny synthetic task pools: the predictor lowers the critic gap, the coverage settles in
[c_min, c_max], resume takes the same next step, checkpoints carry their config."""

import json

import pytest
import torch
from safetensors.torch import save_file

from training.geoformer import checkpoint as ckpt
from training.geoformer.config import GeoFormerConfig, get_config
from training.geoformer.data import get_batch, synthetic_pools
from training.geoformer.train import Trainer, main

TINY = get_config("tiny")


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def pools():
    return synthetic_pools(TINY, tasks=2, frames=12, seed=0)


def eval_batch(pools):
    return get_batch(pools, 16, torch.Generator().manual_seed(99), torch.device("cpu"))


def test_get_batch_pairs_within_task():
    a = torch.zeros(3, 3, 48, 64, dtype=torch.uint8)
    pools = {"a": type("P", (), {"ego": a, "robot": a})(), "b": type("P", (), {"ego": a + 200, "robot": a + 200})()}
    ego, rob = get_batch(pools, 64, torch.Generator().manual_seed(0), torch.device("cpu"))
    assert ego.shape == (64, 3, 48, 64) and ego.dtype == torch.float32
    assert torch.equal(ego.flatten(1).mean(1), rob.flatten(1).mean(1))  # every ego paired with its own task
    assert 0 < (ego.flatten(1).mean(1) > 0.5).float().mean() < 1          # both tasks drawn


def test_predictor_updates_lower_the_critic_gap(pools):
    cfg = TINY.replace(seed=4, lr_predictor=1e-3, lr_critic=1e-3)
    tr = Trainer(cfg, pools)
    eb = eval_batch(pools)
    # 1) the critic learns to tell real ego frames from composites (predictor held still, no gate)
    tr.cfg = cfg.replace(critic_margin=1e9)
    for g in tr.opt_g.param_groups:
        g["lr"] = 0.0
    for _ in range(30):
        tr.step()
    before = tr.evaluate(*eb)["eval_gap"]
    assert before > 0.05, before
    # 2) the predictor trains against that critic (critic frozen): its composites look more real to it
    tr.cfg = cfg.replace(max_critic_updates=0)
    for g in tr.opt_g.param_groups:
        g["lr"] = cfg.lr_predictor
    for _ in range(20):
        log = tr.step()
        assert log["critic_updates"] == 0
    after = tr.evaluate(*eb)["eval_gap"]
    assert after < 0.7 * before, (before, after)


def test_short_run_brings_coverage_into_range(pools):
    """Training takes a near-identity warp (coverage ~1) into [c_min, c_max]. This config (the paper's gate,
    unscaled adversarial term, lr 1e-3) oscillates around the band, and where it is at one step depends on float
    rounding (another CPU's kernels left seed 1 at 0.81 at step 50): the median over steps 30-80 must be in range.
    Measured on seeds 0-5: medians 0.43-0.67, single values 0.31-0.83."""
    cfg = TINY.replace(seed=1, lr_predictor=1e-3, lr_critic=1e-3)
    tr = Trainer(cfg, pools)
    eb = eval_batch(pools)
    start = tr.evaluate(*eb)["eval_coverage"]
    assert start > cfg.coverage_max  # a near-identity warp covers almost all of the ego canvas
    logs, covs = [], []
    for k in range(1, 81):
        logs.append(tr.step())
        if k >= 30 and k % 10 == 0:
            covs.append(tr.evaluate(*eb)["eval_coverage"])
    median = sorted(covs)[len(covs) // 2]
    assert cfg.coverage_min <= median <= cfg.coverage_max, covs
    assert sum(log["critic_updates"] for log in logs) > 0
    gated = [log for log in logs if log["critic_updates"] < cfg.max_critic_updates]
    assert all(log["critic_gap"] >= cfg.critic_margin for log in gated)  # only the gate stops critic updates
    assert all(log["grad_norm"] == log["grad_norm"] for log in logs)   # finite


def test_resume_gives_the_same_next_step(tmp_path, pools):
    a = Trainer(TINY, pools)
    for _ in range(4):
        a.step()
    a.best_score = 12.5  # the selected checkpoint's score survives a resume
    a.save(tmp_path / "state.safetensors")
    next_a = a.step()
    b = Trainer(TINY, pools)
    b.load(tmp_path / "state.safetensors")
    assert b.step_count == 4 and b.best_score == 12.5
    next_b = b.step()
    assert next_a == next_b
    for pa, pb in zip(a.model.parameters(), b.model.parameters()):
        assert torch.equal(pa, pb)
    for pa, pb in zip(a.critic.parameters(), b.critic.parameters()):
        assert torch.equal(pa, pb)


def test_model_checkpoint_round_trip(tmp_path, pools):
    tr = Trainer(TINY, pools)
    refs = {"task0": pools["task0"].robot[0]}
    ckpt.save_model(tmp_path / "m.safetensors", tr.model, meta={"note": "x"}, references=refs)
    model, meta, loaded_refs = ckpt.load_model(tmp_path / "m.safetensors")
    assert model.cfg == TINY and meta == {"note": "x"} and torch.equal(loaded_refs["task0"], refs["task0"])
    for pa, pb in zip(tr.model.parameters(), model.parameters()):
        assert torch.equal(pa, pb)
    save_file({"x": torch.zeros(1)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(ValueError, match="not a GeoFormer checkpoint"):
        ckpt.load_model(tmp_path / "other.safetensors")
    with pytest.raises(ValueError, match="cannot resume"):
        ckpt.load_training(tmp_path / "m.safetensors")
    tr.save(tmp_path / "t.safetensors")
    with pytest.raises(ValueError, match="differs"):
        Trainer(TINY.replace(seed=5), pools).load(tmp_path / "t.safetensors")


def test_config_json_round_trip_and_validation():
    cfg = get_config("paper")
    assert GeoFormerConfig.from_json(cfg.to_json()) == cfg
    assert (cfg.num_steps, cfg.exp_terms, cfg.batch_size, cfg.critic_margin) == (5, 20, 8, 0.3)
    with pytest.raises(ValueError, match="unknown"):
        GeoFormerConfig.from_json(json.dumps({"bogus": 1}))


def test_cli_trains_logs_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["--synthetic", "--config", "tiny", "--out", str(out), "--iterations", "10"]) == 0
    lines = (out / "log.jsonl").read_text().splitlines()
    assert len(lines) == 10 and "loss_g" in json.loads(lines[-1])
    assert "[10/10]" in capsys.readouterr().out
    assert main(["--synthetic", "--config", "tiny", "--out", str(out), "--iterations", "12",
                 "--resume", str(out / "train_state.safetensors")]) == 0
    lines = (out / "log.jsonl").read_text().splitlines()
    assert [json.loads(x)["step"] for x in lines[-2:]] == [11, 12]
    assert ckpt.load_model(out / "geoformer.safetensors")[1]["step"] == 12


def test_ema_predictor_is_averaged_saved_and_resumed(tmp_path, pools):
    cfg = TINY.replace(ema_decay=0.9)
    a = Trainer(cfg, pools)
    start = [p.clone() for p in a.model.parameters()]
    for _ in range(4):
        a.step()
    assert a.inference_model is a.ema and Trainer(TINY, pools).inference_model is not None
    for e, p, p0 in zip(a.ema.parameters(), a.model.parameters(), start):
        assert not torch.equal(e, p) and not torch.equal(e, p0)  # between the start and the trained weights
    a.save(tmp_path / "state.safetensors")
    a.step()
    b = Trainer(cfg, pools)
    b.load(tmp_path / "state.safetensors")
    b.step()
    for pa, pb in zip(a.ema.parameters(), b.ema.parameters()):
        assert torch.equal(pa, pb)
    with pytest.raises(ValueError, match="ema_decay"):
        TINY.replace(ema_decay=1.0)
