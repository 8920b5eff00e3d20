"""Loaders over several episode stores: per-source weighted sampling, windows, normalisation statistics."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from shared.action_layout import ACTION_DIM, HORIZON
from shared.episodes import EpisodeStore
from tests.training.synthetic_store import action_value, write_store
from training.data.loader import (
    EpisodeCatalog, MixedWindows, MixSampler, WindowDataset, action_chunk, load_window, mix_norm_stats,
)
from training.data.mixes import PAPER_TASK_HOURS, check_weights, get_mix, parse_weights
from training.policy.stats import NormStats


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    root = tmp_path_factory.mktemp("stores")
    write_store(root / "ht", "HT", [12, 30, 8], source_k=1, cameras=("top",), hw=(16, 16))
    write_store(root / "g", "G", [20, 20], source_k=2, cameras=("top",), hw=(16, 16))
    write_store(root / "r", "R", [60], source_k=3, cameras=("top",), hw=(16, 16))
    return EpisodeCatalog.open([root / "ht", root / "g", root / "r"])


def test_catalog_groups_episodes_by_their_source_tag(catalog):
    assert {s: len(v) for s, v in catalog.by_source().items()} == {"HT": 3, "G": 2, "R": 1}
    assert catalog.frames_per_source() == {"HT": 50, "G": 40, "R": 60}


def test_weighted_sampling_frequencies_match_the_weights(catalog):
    weights = get_mix("stage2_open_box")  # the paper's task-aligned composition (hours per source)
    hours = PAPER_TASK_HOURS["open_box"]
    assert weights == pytest.approx({s: h / sum(hours.values()) for s, h in hours.items()})
    n = 40_000
    src, ep, step = MixSampler(catalog, weights, seed=3).draw(n)
    sources = np.array([catalog.episodes[e].source for e in ep])
    for s, p in weights.items():
        freq = (sources == s).mean()
        assert abs(freq - p) < 4 * np.sqrt(p * (1 - p) / n), (s, freq, p)  # within 4 sigma of binomial
    # within a source every frame is equally likely: episode 1 of HT holds 30 of its 50 frames
    ht = sources == "HT"
    p_ep1 = 30 / 50
    freq_ep1 = (ep[ht] == 1).mean()
    assert abs(freq_ep1 - p_ep1) < 4 * np.sqrt(p_ep1 * (1 - p_ep1) / ht.sum())
    assert all(0 <= t < catalog.episodes[e].num_steps for e, t in zip(ep[:500], step[:500]))


def test_sampling_is_seeded_and_reproducible(catalog):
    a = MixSampler(catalog, {"HT": 1, "R": 1}, seed=7).draw(100)
    b = MixSampler(catalog, {"HT": 1, "R": 1}, seed=7).draw(100)
    c = MixSampler(catalog, {"HT": 1, "R": 1}, seed=8).draw(100)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[1], c[1]) or not np.array_equal(a[2], c[2])
    s1 = [w["step"] for w, _ in zip(MixedWindows(catalog, {"G": 1}, seed=5, num_samples=20), range(20))]
    s2 = [w["step"] for w, _ in zip(MixedWindows(catalog, {"G": 1}, seed=5, num_samples=20), range(20))]
    assert s1 == s2


def test_window_holds_images_state_chunk_instruction(catalog):
    e = next(i for i, r in enumerate(catalog.episodes) if r.source == "HT" and r.num_steps == 12)
    w = load_window(catalog, e, 5)
    assert w["images"]["top"].dtype == torch.uint8 and w["images"]["top"].shape == (16, 16, 3)
    assert w["actions"].shape == (HORIZON, ACTION_DIM) and w["q"].shape == (ACTION_DIM,)
    np.testing.assert_allclose(w["actions"][0].numpy(), action_value(1, 0, 5), rtol=1e-6)
    np.testing.assert_allclose(w["q"].numpy(), action_value(1, 0, 5) - 0.5, rtol=1e-6)
    # past the end (12 steps): the last action repeats and is marked as padding
    assert w["action_is_pad"].numpy().tolist() == [False] * 7 + [True] * (HORIZON - 7)
    np.testing.assert_allclose(w["actions"][-1].numpy(), action_value(1, 0, 11), rtol=1e-6)
    assert w["instruction"] == "HT task 0" and w["source"] == "HT"


def test_dataloader_batches_as_the_policy_expects(catalog):
    loader = DataLoader(MixedWindows(catalog, get_mix("stage2_open_box"), seed=0, num_samples=8), batch_size=4)
    batches = list(loader)
    assert len(batches) == 2
    b = batches[0]
    assert b["images"]["top"].shape == (4, 16, 16, 3) and b["actions"].shape == (4, HORIZON, ACTION_DIM)
    assert b["q"].shape == (4, ACTION_DIM) and len(b["instruction"]) == 4 and b["action_is_pad"].dtype == torch.bool


def test_window_dataset_covers_every_step_once(catalog):
    ds = WindowDataset(catalog, cameras=("top",))
    assert len(ds) == 150
    last = ds[149]
    assert last["source"] == "R" and last["step"] == 59
    with pytest.raises(IndexError, match="window 150"):
        ds[150]


def test_pooled_norm_stats_equal_hand_computed(catalog):
    q, a = [], []
    for k, (src, lengths) in enumerate([("HT", [12, 30, 8]), ("G", [20, 20]), ("R", [60])], start=1):
        for e, n in enumerate(lengths):
            for t in range(n):
                a.append(action_value(k, e, t))
                q.append(action_value(k, e, t) - 0.5)
    a, q = np.array(a, np.float64), np.array(q, np.float64)
    stats = mix_norm_stats(catalog)
    np.testing.assert_allclose(stats.action_mean, a.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats.action_std, a.std(0), rtol=1e-4)
    np.testing.assert_allclose(stats.q_mean, q.mean(0), rtol=1e-5)


def test_mix_norm_stats_follow_the_weights(tmp_path):
    # two constant sources: HB actions all 1, R actions all 3; weights 1:3 -> mean 2.5, std sqrt(.25*.75)*2
    for src, value in (("HB", 1.0), ("R", 3.0)):
        store = EpisodeStore(tmp_path / src)
        with store.begin_episode(source=src) as w:
            for _ in range(10 if src == "HB" else 40):
                w.add_step(q=np.full(ACTION_DIM, value), action=np.full(ACTION_DIM, value))
    cat = EpisodeCatalog.open([tmp_path / "HB", tmp_path / "R"])
    stats = mix_norm_stats(cat, {"HB": 1, "R": 3}, seed=0, num_samples=50_000)
    sigma = 2 * np.sqrt(0.25 * 0.75)
    tol_mean = 4 * 2 * np.sqrt(0.25 * 0.75 / 50_000)
    np.testing.assert_allclose(stats.action_mean, 2.5, atol=tol_mean)
    np.testing.assert_allclose(stats.action_std, sigma, atol=0.01)
    # the same draws by hand give exactly NormStats.from_data
    _, eps, _ = MixSampler(cat, {"HB": 1, "R": 3}, seed=0).draw(50_000)
    vals = np.array([1.0 if cat.episodes[e].source == "HB" else 3.0 for e in eps])[:, None].repeat(ACTION_DIM, 1)
    hand = NormStats.from_data(vals, vals)
    np.testing.assert_allclose(stats.action_mean, hand.action_mean, rtol=1e-6)
    np.testing.assert_allclose(stats.action_std, hand.action_std, rtol=1e-5)


def test_action_chunk_pads_with_the_last_action():
    acts = np.arange(3 * ACTION_DIM, dtype=np.float32).reshape(3, ACTION_DIM)
    chunk, pad = action_chunk(acts, 1, horizon=4)
    assert chunk[:, 0].tolist() == [24, 48, 48, 48] and pad.tolist() == [False, False, True, True]


def test_bad_arguments_name_the_field(catalog, tmp_path):
    with pytest.raises(ValueError, match=r"weights: source\(s\) \['HB'\]"):
        MixSampler(catalog, {"HB": 1.0, "R": 1.0})
    with pytest.raises(ValueError, match="weights: unknown source 'X'"):
        check_weights({"X": 1})
    with pytest.raises(ValueError, match=r"weights\.R: must be finite"):
        check_weights({"R": -1})
    with pytest.raises(ValueError, match=r"weights\.G: expected a number"):
        parse_weights("G=abc")
    with pytest.raises(KeyError, match="unknown mix 'nope'; valid: stage1_broad_ego"):
        get_mix("nope")
    with pytest.raises(KeyError, match=r"cameras: \['wrist_left'\] not recorded"):
        load_window(catalog, 0, 0, cameras=("wrist_left",))
    with pytest.raises(FileNotFoundError, match="dataset.json missing"):
        EpisodeCatalog.open([tmp_path / "absent"])
    with pytest.raises(ValueError, match="num_samples"):
        MixedWindows(catalog, {"R": 1}, num_samples=-1)
    assert parse_weights("HT=1,R=3") == {"HT": 0.25, "R": 0.75}


def test_workers_split_num_samples_and_stay_reproducible(catalog):
    def steps():
        ds = MixedWindows(catalog, {"HT": 1, "R": 1}, seed=2, num_samples=10, cameras=("top",))
        return sorted((b["episode"][i], int(b["step"][i])) for b in DataLoader(ds, batch_size=3, num_workers=2)
                      for i in range(len(b["step"])))
    first = steps()
    assert len(first) == 10 and first == steps()


def test_camera_slots_let_ego_sources_fill_the_policy_cameras(tmp_path):
    write_store(tmp_path / "hb", "HB", [5], cameras=("ego",), hw=(16, 16))
    write_store(tmp_path / "r", "R", [5], cameras=("top", "wrist_left"), hw=(16, 16))
    cat = EpisodeCatalog.open([tmp_path / "hb", tmp_path / "r"])
    slots = {"top": ("top", "ego"), "wrist_left": ("wrist_left",)}
    ego = load_window(cat, 0, 2, cameras=slots, blank_missing=True)
    assert ego["image_mask"] == {"top": True, "wrist_left": False}
    assert ego["images"]["top"].float().mean() > 0 and ego["images"]["wrist_left"].sum() == 0
    robot = load_window(cat, 1, 2, cameras=slots, blank_missing=True)
    assert robot["image_mask"] == {"top": True, "wrist_left": True}
    batch = next(iter(DataLoader(MixedWindows(cat, {"HB": 1, "R": 1}, seed=0, num_samples=8, cameras=slots,
                                              blank_missing=True), batch_size=8)))
    assert batch["images"]["wrist_left"].shape == (8, 16, 16, 3)
    assert batch["image_mask"]["wrist_left"].tolist() == [s == "R" for s in batch["source"]]
    with pytest.raises(KeyError, match=r"cameras: \['wrist_left'\] not recorded"):
        load_window(cat, 0, 0, cameras=slots)


def _dagger_store(root):
    """R: one plain demo (20 steps) and one DAgger recovery (40 steps, the operator engaged from step 15)."""
    write_store(root / "r", "R", [20], source_k=3, cameras=("top",), hw=(16, 16))
    store = EpisodeStore(root / "dagger")
    with store.begin_episode(source="R", instruction="recover", task="pick_place", seed=7, intervention=True,
                             generator="dagger") as w:
        for t in range(40):
            a = action_value(4, 0, t)
            w.add_step(q=a - 0.5, action=a, images={"top": np.zeros((16, 16, 3), np.uint8)}, intervention=t >= 15,
                       stamp_ns=int(t * 1e9 / 30))
    return [root / "r", root / "dagger"]


def test_dagger_episodes_train_only_from_the_takeover_on(tmp_path):
    """Before the takeover a DAgger episode's actions are the failing policy's own: no window starts there."""
    from training.train.batches import StratifiedBatches
    roots = _dagger_store(tmp_path)
    cat = EpisodeCatalog.open(roots)
    (plain, rec) = cat.episodes
    assert (plain.first_step, plain.train_steps, rec.first_step, rec.train_steps) == (0, 20, 15, 25)
    assert cat.frames_per_source() == {"R": 45}
    _, ep, step = MixSampler(cat, {"R": 1.0}, seed=0).draw(20_000)
    assert step[ep == 1].min() == 15 and step[ep == 1].max() == 39 and step[ep == 0].max() == 19
    assert np.mean(ep == 1) == pytest.approx(25 / 45, abs=0.02)  # uniform over the trainable frames
    batches = StratifiedBatches(cat, {"R": 1.0}, 32, seed=1)
    rows = [batches.batch(k) for k in range(50)]
    assert min(int(t) for e, ts, _ in rows for t in ts[e == 1]) == 15
    rec_ep = cat.episode(1)
    want = NormStats.from_data(np.concatenate([cat.episode(0).q, rec_ep.q[15:]]),
                               np.concatenate([cat.episode(0).action, rec_ep.action[15:]]))
    got = mix_norm_stats(cat)
    np.testing.assert_allclose(got.action_mean, want.action_mean, rtol=1e-6)
    every = EpisodeCatalog.open(roots, intervention_labels=False)
    assert every.episodes[1].first_step == 0 and every.frames_per_source() == {"R": 60}
