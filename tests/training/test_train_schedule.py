"""The cosine / warmup schedule (hand-computed values) and the per-batch source composition."""

import math

import numpy as np
import pytest

from tests.training.synthetic_store import write_store
from training.data.catalog import EpisodeCatalog
from training.train.batches import StratifiedBatches, per_source_counts, rank_slice
from training.train.config import get_train_config, train_config_names
from training.train.schedule import cosine_with_warmup


def test_cosine_with_warmup_hand_values():
    # warmup 4, peak 1.0, final 0.1, decay ends at 14
    assert cosine_with_warmup(0, 4, 1.0, 0.1, 14) == pytest.approx(1 / 5)
    assert cosine_with_warmup(3, 4, 1.0, 0.1, 14) == pytest.approx(4 / 5)
    assert cosine_with_warmup(4, 4, 1.0, 0.1, 14) == pytest.approx(1.0)
    # halfway through the decay: final + (peak - final) / 2
    assert cosine_with_warmup(9, 4, 1.0, 0.1, 14) == pytest.approx(0.55)
    # a quarter: 0.1 + 0.9 * (1 + cos(pi/4)) / 2
    s = cosine_with_warmup(6.5, 4, 1.0, 0.1, 14)
    assert s == pytest.approx(0.1 + 0.45 * (1 + math.cos(math.pi / 4)))
    assert cosine_with_warmup(14, 4, 1.0, 0.1, 14) == pytest.approx(0.1)
    assert cosine_with_warmup(500, 4, 1.0, 0.1, 14) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="decay_steps"):
        cosine_with_warmup(0, 5, 1.0, 0.1, 5)


def test_paper_configs_match_the_appendix_tables():
    s1, s2, s3 = (get_train_config(f"paper-stage{i}") for i in (1, 2, 3))
    assert (s1.batch_size, s1.steps, s1.warmup_steps, s1.peak_lr, s1.final_lr) == (512, 100_000, 5000, 7e-5,
                                                                                   pytest.approx(7e-6))
    assert (s2.batch_size, s2.steps, s2.warmup_steps, s2.peak_lr) == (128, 50_000, 2800, 3.5e-5)
    assert (s3.batch_size, s3.steps, s3.warmup_steps, s3.peak_lr) == (128, 50_000, 2800, 2.5e-5)
    assert s2.mix == pytest.approx({"HT": 1 / 3, "G": 1 / 3, "R": 1 / 3}) and s3.mix == {"R": 1.0}
    assert set(train_config_names()) >= {"cpu-stage1", "cpu-stage2", "cpu-stage3", "cpu-stage3-short", "cpu-robot-only"}
    with pytest.raises(KeyError, match="valid"):
        get_train_config("nope")
    with pytest.raises(ValueError, match="stage"):
        s3.with_(stage=4)


def test_per_source_counts_keep_one_to_one_to_one():
    w = {"HT": 1.0, "G": 1.0, "R": 1.0}
    for step in range(6):
        c = per_source_counts(w, 32, step)
        assert sum(c.values()) == 32 and sorted(c.values()) == [10, 11, 11]
    # over three steps the extra windows rotate: exactly 32 each
    total = {s: sum(per_source_counts(w, 32, k)[s] for k in range(3)) for s in w}
    assert total == {"G": 32, "HT": 32, "R": 32}
    assert per_source_counts(w, 12) == {"G": 4, "HT": 4, "R": 4}
    assert per_source_counts({"HT": 3, "R": 1}, 8) == {"HT": 6, "R": 2}


def test_stratified_batches_composition_and_determinism(tmp_path):
    write_store(tmp_path / "ht", "HT", [30, 50], source_k=1)
    write_store(tmp_path / "g", "G", [40], source_k=2)
    write_store(tmp_path / "r", "R", [20, 20, 20], source_k=3)
    cat = EpisodeCatalog.open([tmp_path / "ht", tmp_path / "g", tmp_path / "r"])
    sb = StratifiedBatches(cat, {"HT": 1, "G": 1, "R": 1}, 12, seed=3)
    eps, steps, srcs = sb.batch(7)
    assert sorted(srcs.count(s) for s in ("HT", "G", "R")) == [4, 4, 4]
    assert all(cat.episodes[e].source == s for e, s in zip(eps, srcs))
    assert all(0 <= t < cat.episodes[e].num_steps for e, t in zip(eps, steps))
    again = StratifiedBatches(cat, {"HT": 1, "G": 1, "R": 1}, 12, seed=3).batch(7)
    assert np.array_equal(again[0], eps) and np.array_equal(again[1], steps)
    assert not np.array_equal(sb.batch(8)[1], steps)
    # frames, not episodes, are uniform: the 50-step HT episode gets ~5/8 of HT windows
    ht = [e for k in range(200) for e, s in zip(*sb.batch(k)[::2]) if s == "HT"]
    share = np.mean([cat.episodes[e].num_steps == 50 for e in ht])
    assert 0.55 < share < 0.70
    with pytest.raises(ValueError, match="HB"):
        StratifiedBatches(cat, {"HB": 1.0}, 4)


def test_rank_slices_cover_the_batch():
    assert [rank_slice(8, r, 2) for r in (0, 1)] == [slice(0, 4), slice(4, 8)]
    with pytest.raises(ValueError, match="divisible"):
        rank_slice(7, 0, 2)
