"""One training stage end to end on small synthetic stores: exact resume, checkpoints, config checks, and a
2-process gloo DDP run (torchrun, real processes) against one process on the same global batch."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from tests.training.synthetic_store import write_store
from training.policy import load_checkpoint
from training.train.config import get_train_config
from training.train.trainer import train_stage

CAMS = ("top", "wrist_left", "wrist_right")
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    root = tmp_path_factory.mktemp("stores")
    write_store(root / "ht", "HT", [30, 25], source_k=1, cameras=("ego",))
    write_store(root / "g", "G", [40], source_k=2, cameras=CAMS)
    write_store(root / "r", "R", [35, 20], source_k=3, cameras=CAMS)
    return root


def _weights(path) -> dict:
    return load_file(str(path))


def _flat(weights: dict) -> torch.Tensor:
    """Every tensor of a checkpoint as one float vector, in name order."""
    return torch.cat([weights[k].float().flatten() for k in sorted(weights)])


def test_resume_trains_the_same_steps(stores, tmp_path):
    cfg = get_train_config("test-tiny-stage3")  # augmentation on: its draws must resume too
    data = [stores / "r"]
    straight = train_stage(cfg, data, tmp_path / "a", progress=False, device="cpu")
    assert straight["done"] and straight["step"] == cfg.steps
    part = train_stage(cfg, data, tmp_path / "b", until_step=2, progress=False, device="cpu")
    assert part["step"] == 2 and not part["done"]
    assert json.loads((tmp_path / "b" / "metrics.jsonl").read_text().splitlines()[-1])["step"] == 2
    resumed = train_stage(cfg, data, tmp_path / "b", progress=False, device="cpu")
    assert resumed["step"] == cfg.steps
    a, b = _weights(tmp_path / "a" / "policy.safetensors"), _weights(tmp_path / "b" / "policy.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    rows = lambda p: [json.loads(x)["loss"] for x in (p / "metrics.jsonl").read_text().splitlines()]  # noqa: E731
    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    assert (tmp_path / "a" / "loss.png").stat().st_size > 1000


def test_checkpoint_holds_config_stats_and_provenance(stores, tmp_path):
    cfg = get_train_config("test-tiny-stage2")
    train_stage(cfg, [stores / "ht", stores / "g", stores / "r"], tmp_path / "s2", progress=False, device="cpu")
    ck = load_checkpoint(tmp_path / "s2" / "policy.safetensors")
    assert ck.extra["trained"] is True and ck.extra["stage"] == 2 and ck.extra["step"] == cfg.steps
    assert ck.extra["frames_per_source"] == {"HT": 55, "G": 40, "R": 55}
    assert tuple(ck.config.camera_hw) == (48, 64) and ck.config.name == "test-tiny"
    # normalisation stats come from the data (actions ~ source*10 + episode: far from the joint-limit defaults)
    assert float(ck.stats.action_mean[0]) > 5.0
    # stage 3 starts from stage 2's weights and keeps its model config
    s3 = train_stage(get_train_config("test-tiny-stage3"), [stores / "r"], tmp_path / "s3",
                     init=str(tmp_path / "s2" / "policy.safetensors"), progress=False, device="cpu")
    assert load_checkpoint(s3["checkpoint"]).extra["init"].endswith("s2/policy.safetensors")


def test_a_run_folder_refuses_another_config(stores, tmp_path):
    cfg = get_train_config("test-tiny-stage3")
    train_stage(cfg, [stores / "r"], tmp_path / "run", until_step=1, progress=False, device="cpu")
    with pytest.raises(ValueError, match="different config"):
        train_stage(cfg.with_(peak_lr=1e-3), [stores / "r"], tmp_path / "run", progress=False, device="cpu")
    with pytest.raises(ValueError, match="HB"):
        train_stage(get_train_config("test-tiny-stage1"), [stores / "r"], tmp_path / "x", progress=False,
                    device="cpu")


def _cli(args, nproc=None):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    if nproc:
        cmd = [str(Path(sys.executable).with_name("torchrun")), "--standalone", f"--nproc_per_node={nproc}",
               "-m", "training.train", *args]
    else:
        cmd = [sys.executable, "-m", "training.train", *args]
    out = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_two_process_gloo_ddp_matches_one_process(stores, tmp_path):
    common = ["--config", "test-tiny-stage2", "--data", str(stores / "ht"), str(stores / "g"), str(stores / "r"),
              "--device", "cpu", "--no-progress"]
    one = _cli([*common, "--out", str(tmp_path / "one")])
    two = _cli([*common, "--out", str(tmp_path / "two")], nproc=2)
    assert one["step"] == two["step"] == 4
    a, b = _weights(tmp_path / "one" / "policy.safetensors"), _weights(tmp_path / "two" / "policy.safetensors")
    # float reduction order differs between one process and two (allreduce): compare the weight difference with how
    # far training moved them, over the whole parameter vector. Per element it is not bounded: Adam normalises a
    # gradient that is zero in theory (the attention key bias) but float noise in practice into a full-size step
    # (max |a - b| 1.4e-5 on an AVX2 machine, under 1e-5 on another; ||a - b|| / ||a - init|| 3.5e-4 measured)
    diff = float((_flat(a) - _flat(b)).norm())
    assert one["loss"] == pytest.approx(two["loss"], rel=1e-5)
    # and training moved the weights (the comparison is not between two untouched inits)
    init = _cli([*common, "--out", str(tmp_path / "zero"), "--until-step", "0", "--threads", "1"])
    z = _weights(Path(init["checkpoint"]))
    moved = float((_flat(a) - _flat(z)).norm())
    assert moved > 1e-3, moved
    assert diff < 1e-3 * moved, (diff, moved)


def test_threads_must_be_positive(capsys):
    from training.train.__main__ import parse

    with pytest.raises(SystemExit):
        parse(["--config", "test-tiny-stage3", "--data", "x", "--out", "y", "--threads", "0"])
    assert "--threads: must be >= 1" in capsys.readouterr().err


def test_failed_demonstrations_are_left_out(stores, tmp_path):
    write_store(tmp_path / "failed", "R", [15], source_k=4, cameras=CAMS, meta_extra={"success": False})
    cfg = get_train_config("test-tiny-stage3").with_(steps=1, warmup_steps=0)
    s = train_stage(cfg, [stores / "r", tmp_path / "failed"], tmp_path / "run", progress=False, device="cpu")
    ck = load_checkpoint(s["checkpoint"])
    assert ck.extra["frames_per_source"] == {"R": 55}
    kept = train_stage(cfg.with_(drop_failed=False), [stores / "r", tmp_path / "failed"], tmp_path / "run2",
                       progress=False, device="cpu")
    assert load_checkpoint(kept["checkpoint"]).extra["frames_per_source"] == {"R": 70}


def test_an_error_mid_run_saves_the_steps_done(stores, tmp_path, monkeypatch):
    """A dead DataLoader worker (or any error in the loop) ends the run at a saved, resumable state of the steps
    it completed, and the resumed run ends bit-identical to an uninterrupted one."""
    import training.train.trainer as trainer

    cfg = get_train_config("test-tiny-stage3")  # save_every 2: an error after step 3 would lose step 3
    data = [stores / "r"]
    straight = train_stage(cfg, data, tmp_path / "a", progress=False, device="cpu")
    real_step, calls = trainer._step, {"n": 0}

    def failing(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise RuntimeError("DataLoader worker (pid 1234) is killed by signal: Terminated.")
        return real_step(*a, **kw)

    monkeypatch.setattr(trainer, "_step", failing)
    with pytest.raises(RuntimeError, match="killed by signal"):
        train_stage(cfg, data, tmp_path / "b", progress=False, device="cpu")
    assert load_checkpoint(tmp_path / "b" / "policy.safetensors").extra["step"] == 3
    monkeypatch.setattr(trainer, "_step", real_step)
    resumed = train_stage(cfg, data, tmp_path / "b", progress=False, device="cpu")
    assert resumed["step"] == straight["step"] == cfg.steps
    a, b = _weights(tmp_path / "a" / "policy.safetensors"), _weights(tmp_path / "b" / "policy.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_resume_drops_log_rows_past_the_saved_state(stores, tmp_path):
    """Rows logged after the last save (a run killed between saves) are trained again on resume: the log keeps
    each step once, in order, and a torn last line is dropped."""
    cfg = get_train_config("test-tiny-stage3")
    run = tmp_path / "r"
    train_stage(cfg, [stores / "r"], run, until_step=2, progress=False, device="cpu")
    log = run / "metrics.jsonl"
    log.write_text(log.read_text() + json.dumps({"step": 3, "loss": 9.0}) + "\n" + '{"step": 4, "lo')
    train_stage(cfg, [stores / "r"], run, progress=False, device="cpu")
    steps = [json.loads(x)["step"] for x in log.read_text().splitlines()]
    assert steps == list(range(1, cfg.steps + 1))
    assert 9.0 not in [json.loads(x)["loss"] for x in log.read_text().splitlines()]


def test_seed_flag_sets_the_config_seed(capsys):
    from training.train.__main__ import parse

    a = parse(["--config", "test-tiny-stage3", "--data", "x", "--out", "y", "--seed", "3"])
    assert a.cfg.seed == 3 and a.cfg.name == "test-tiny-stage3"
    assert parse(["--config", "test-tiny-stage3", "--data", "x", "--out", "y"]).cfg.seed == 0
    with pytest.raises(SystemExit):
        parse(["--config", "test-tiny-stage3", "--data", "x", "--out", "y", "--seed", "-1"])
    assert "--seed: must be >= 0" in capsys.readouterr().err
