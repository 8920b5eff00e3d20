"""The stable recipe at the tiny size (issue 10): training improves the held-out critic gap and keeps the held-out
coverage in [c_min, c_max]; checkpoint selection reads only unpaired held-out signals, never ground truth."""

import copy
import json
import subprocess
import sys

import pytest
import torch

from tests.conftest import REPO
from training.geoformer import checkpoint as ckpt
from training.geoformer.config import get_config
from training.geoformer.data import get_batch, synthetic_pools
from training.geoformer.train import Trainer, selection_score, train

RECIPE = get_config("tiny-default")


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def pools():
    return synthetic_pools(RECIPE, tasks=2, frames=12, seed=0)


@pytest.fixture(scope="module")
def heldout_batch():
    """Unpaired held-out frames: other scenes (seed 2), every ego frame drawn with a random robot frame."""
    held = synthetic_pools(RECIPE, tasks=2, frames=8, seed=2)
    return get_batch(held, 16, torch.Generator().manual_seed(99), torch.device("cpu"))


def test_recipe_uses_the_fixes():
    default = get_config("default")
    for cfg in (RECIPE, default):
        assert (cfg.gate_on, cfg.adv_scale) == ("current", "rms")
    assert get_config("paper").gate_on == "history" and get_config("paper").adv_scale == "none"


def test_tiny_recipe_improves_the_heldout_gap_and_keeps_coverage(pools, heldout_batch):
    """Three seeds: one seed's trajectory is chaotic in float rounding (another CPU's kernels took seed 0 elsewhere),
    so the gap is compared on the mean over seeds and coverage is required of every seed. Measured on seeds 0-5 of
    one machine: trained gap 0.001-0.012 against untrained 0.011-0.029 (5 of 6 lower), coverage 0.55-0.62. The
    unpaired agreement (the selection signal) moves within seed noise at this size (4 of 6 seeds up, mean +0.1 dB),
    so it is not asserted here; at sim size it tracks held-out PSNR (docs/geoformer_study.md)."""
    gaps = []
    for seed in (0, 1, 2):
        cfg = RECIPE.replace(seed=seed)
        tr = Trainer(cfg, pools)
        start = copy.deepcopy(tr.model)
        logs = [tr.step() for _ in range(cfg.iterations)]
        trained, untrained = tr.evaluate(*heldout_batch), tr.evaluate(*heldout_batch, model=start)
        # the same (final) critic tells the untrained predictor's composites from real ego frames better
        gaps.append((trained["eval_gap"], untrained["eval_gap"]))
        assert cfg.coverage_min <= trained["eval_coverage"] <= cfg.coverage_max, (seed, trained)
        assert untrained["eval_coverage"] > cfg.coverage_max  # a near-identity warp covers most of the canvas
        late = logs[len(logs) // 2:]
        assert all(cfg.coverage_min - 0.1 <= log["coverage"] <= cfg.coverage_max + 0.1 for log in late), seed
        assert sum(log["critic_updates"] for log in logs) > 0
    trained_gap, untrained_gap = (sum(g) / len(gaps) for g in zip(*gaps))
    assert trained_gap < untrained_gap, gaps


def test_selection_reads_only_unpaired_heldout_signals(tmp_path, pools, heldout_batch):
    cfg = RECIPE.replace(iterations=30, eval_every=5)
    train(Trainer(cfg, pools), cfg.iterations, tmp_path, heldout_batch, log=lambda _: None, data="synthetic")
    rows = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    evals = [r for r in rows if "eval_agree" in r]
    assert [r["step"] for r in evals] == list(range(5, 31, 5))
    scored = [(selection_score(r, cfg), r["step"]) for r in evals]
    eligible = [(s, step) for s, step in scored if s is not None]
    assert eligible, scored
    _, meta, _ = ckpt.load_model(tmp_path / "geoformer-best.safetensors")
    assert meta["step"] == max(eligible)[1]
    assert set(meta["selection"]) == {"eval_gap", "eval_coverage", "eval_agree"}
    assert cfg.coverage_min <= meta["selection"]["eval_coverage"] <= cfg.coverage_max
    assert selection_score({"eval_coverage": 0.95, "eval_agree": 99.0}, cfg) is None  # out of range: never picked


def test_training_never_imports_the_ground_truth_side():
    """The training loop and its selection cannot read ground truth: they do not even load the modules that do."""
    code = ("import sys, training.geoformer.train\n"
            "print(','.join(sorted(m for m in sys.modules if m.startswith('training.geoformer'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    loaded = out.stdout.strip().split(",")
    assert "training.geoformer.train" in loaded
    for gt_side in ("evaluate", "baselines", "aligner", "study", "study_report"):
        assert f"training.geoformer.{gt_side}" not in loaded, loaded
