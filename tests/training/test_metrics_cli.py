"""python -m training.metrics compare / pair over real EpisodeStores, as a user runs them."""

import json
import subprocess
import sys

import numpy as np
import pytest

from shared.episodes import EpisodeStore
from tests.conftest import REPO, imported_top_level
from training.metrics.__main__ import main


def write_store(root, source, phases, speed, cam_value=None, seed=0):
    """One episode per phase: both arms swing sinusoidally, hands close and open; an optional flat camera."""
    rng = np.random.default_rng(seed)
    store = EpisodeStore(root)
    for k, phase in enumerate(phases):
        n = 60 + 15 * k
        t = np.arange(n) / 30.0
        with store.begin_episode(source=source, task="pick_place", seed=k) as w:
            for i in range(n):
                a = np.zeros(24)
                a[0:6] = 0.5 * np.sin(speed * t[i] + phase) + 0.01 * rng.normal(size=6)
                a[12:18] = 0.3 * np.cos(speed * t[i] + phase)
                a[6:12] = a[18:24] = 0.5 + 0.5 * np.sin(2 * speed * t[i])
                images = None if cam_value is None else {"cam": np.full((8, 8, 3), cam_value + i % 3, np.uint8)}
                w.add_step(q=a, action=a, images=images)
    return root


@pytest.fixture
def stores(tmp_path):
    human = write_store(tmp_path / "human", "HT", [0.0, 1.0, 2.0], 2.0, cam_value=100, seed=1)
    robot = write_store(tmp_path / "robot", "R", [0.5, 1.5, 2.5], 1.5, cam_value=110, seed=2)
    return human, robot


def run(*args):
    return subprocess.run([sys.executable, "-m", "training.metrics", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_compare_prints_the_metrics_and_writes_figures_and_json(stores, tmp_path):
    human, robot = stores
    out = tmp_path / "out"
    p = run("compare", human, robot, "--out", out, "--samples", 150)
    assert p.returncode == 0, p.stderr
    assert "IoU_PCA (40x40)" in p.stdout and "OVL mean" in p.stdout
    fig = json.loads((out / "alignment.json").read_text())
    assert fig["samples"] == {"a": 150, "b": 150}
    assert set(fig["ovl"]) == {"left_arm", "left_hand", "right_arm", "right_hand"}
    assert 0 < fig["iou_pca"] < 1 and 0 < fig["mean_ovl"] < 1
    assert fig["mean_ovl"] == pytest.approx(np.mean(list(fig["ovl"].values())))
    for png in ("pca_support.png", "kde.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_store_against_itself_overlaps_fully(stores, capsys):
    human, _ = stores
    assert main(["compare", str(human), str(human)]) == 0  # all frames (fewer than --samples): the same set twice
    text = capsys.readouterr().out
    assert "IoU_PCA (40x40) 1.0000" in text and "OVL mean        1.0000" in text


def test_pair_pairs_episodes_one_to_one_and_scores_the_frame_pairs(stores, tmp_path):
    human, robot = stores
    out = tmp_path / "pairs"
    p = run("pair", human, robot, "--out", out, "--camera-human", "cam", "--camera-robot", "cam")
    assert p.returncode == 0, p.stderr
    res = json.loads((out / "pairing.json").read_text())
    assert sorted(x["ego"] for x in res["pairs"]) == sorted(x["robot"] for x in res["pairs"]) == [0, 1, 2]
    for x in res["pairs"]:
        assert x["skipped"] is None and len(x["frames_ego"]) == len(x["frames_robot"]) == len(x["psnr"])
        assert x["c_pair"] == pytest.approx(res["cost_matrix"][x["ego"]][x["robot"]])
    medians = [np.median(x["psnr"]) for x in res["pairs"]]
    assert res["psnr_median_then_mean"] == pytest.approx(np.mean(medians))
    assert "PSNR (per-pair median, then mean)" in p.stdout


def test_bad_input_is_a_clear_error(stores, tmp_path, capsys):
    human, robot = stores
    assert main(["compare", str(tmp_path / "nowhere"), str(robot)]) == 2
    assert "dataset.json missing" in capsys.readouterr().err
    assert main(["compare", str(human), str(robot), "--source-a", "G"]) == 2
    assert "no episodes with source 'G'" in capsys.readouterr().err
    assert main(["pair", str(human), str(robot), "--camera-human", "cam"]) == 2
    assert "--camera-robot: give both" in capsys.readouterr().err
    assert main(["pair", str(human), str(robot), "--camera-human", "cam", "--camera-robot", "top"]) == 2
    assert "unknown camera 'top'" in capsys.readouterr().err


def test_action_metrics_load_without_torch_or_matplotlib():
    mods = ["standardise", "pca_support", "kde", "motion", "dtw", "pairing", "compare", "stores"]
    assert imported_top_level("training.metrics", mods, ("torch", "kornia", "matplotlib")) == []
