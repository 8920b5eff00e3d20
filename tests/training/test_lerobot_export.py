"""Export to the LeRobot v3.0 layout and reload it with the reader written against the published format."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from services.robot_sim.config import get_config
from services.robot_sim.expert import run_expert_episode
from shared.episodes import EpisodeFormatError, EpisodeStore
from tests.conftest import REPO
from tests.training.synthetic_store import write_store
from training.data import lerobot_format as F
from training.data.lerobot_export import ExportOptions, export_lerobot
from training.data.lerobot_read import LeRobotFormatError, LeRobotV3
from training.data.catalog import EpisodeCatalog


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)))


@pytest.fixture(scope="module")
def expert_export(tmp_path_factory):
    root = tmp_path_factory.mktemp("expert")
    store = EpisodeStore(root / "r")
    cfg = get_config("pick_place_fast").with_(render=True, image_hw=(48, 64))
    for seed, steps in ((0, 30), (1, 25)):
        run_expert_episode(cfg, seed, store, max_steps=steps)
    catalog = EpisodeCatalog.open([root / "r"])
    report = export_lerobot(catalog, root / "v3", progress=False)
    return catalog, report, LeRobotV3(root / "v3")


def test_export_reload_round_trip_of_expert_episodes(expert_export):
    catalog, report, ds = expert_export
    assert report["episodes"] == 2 and report["frames"] == 55 and len(ds) == 2
    assert ds.info["codebase_version"] == "v3.0" and ds.info["total_frames"] == 55 and ds.fps == 30
    assert ds.video_keys == [f"observation.images.{c}" for c in ("top", "wrist_left", "wrist_right")]
    for i in range(2):
        src, got = catalog.episode(i), ds.episode(i)
        assert got["length"] == len(src) and got["source"] == "R"
        np.testing.assert_array_equal(got["action"], src.action)  # float32 both ways: exact
        np.testing.assert_array_equal(got["observation.state"], src.q)
        assert got["tasks"] == src.instruction and got["meta"]["tasks"] == [src.meta["instruction"]]
        np.testing.assert_allclose(got["timestamp"], np.arange(len(src)) / 30, atol=1e-6)
        for cam in src.cameras:
            frames = got["frames"][f"observation.images.{cam}"]
            assert frames.shape == (len(src), 48, 64, 3)
            assert min(psnr(frames[t], src.frame(cam, t)) for t in range(len(src))) > 28  # H.264 vs the JPEGs
    # episode boundaries: rows and video time spans are contiguous
    e0, e1 = ds.episodes
    assert (e0["dataset_from_index"], e0["dataset_to_index"], e1["dataset_to_index"]) == (0, 30, 55)
    key = "videos/observation.images.top/"
    assert e1[key + "from_timestamp"] == pytest.approx(e0[key + "to_timestamp"]) == pytest.approx(1.0)


def test_stats_and_features_follow_the_format(expert_export):
    catalog, _, ds = expert_export
    acts = np.concatenate([catalog.episode(i).action for i in range(2)]).astype(np.float64)
    st = ds.stats["action"]
    np.testing.assert_allclose(st["mean"], acts.mean(0), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(st["std"], acts.std(0), rtol=1e-6, atol=1e-9)
    assert set(st) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    img = ds.stats["observation.images.top"]
    assert np.asarray(img["mean"]).shape == (3, 1, 1) and 0 <= np.min(img["min"]) <= np.max(img["max"]) <= 1
    ft = ds.features["observation.images.top"]
    assert ft["dtype"] == "video" and ft["shape"] == [48, 64, 3] and ft["info"]["video.codec"] == "h264"
    assert ds.features["action"]["shape"] == [24] and len(ds.features["action"]["names"]) == 24


def test_several_stores_and_rolling_files(tmp_path):
    write_store(tmp_path / "r", "R", [6, 5, 4], source_k=3, hw=(16, 16))
    write_store(tmp_path / "g", "G", [7], source_k=2, hw=(16, 16), instructions=["fold the cloth"])
    catalog = EpisodeCatalog.open([tmp_path / "r", tmp_path / "g"])
    opt = ExportOptions(data_file_mb=1e-6, video_file_mb=1e-6, chunks_size=2)  # every episode in a new file
    export_lerobot(catalog, tmp_path / "v3", opt, progress=False)
    ds = LeRobotV3(tmp_path / "v3")
    where = [(e["data/chunk_index"], e["data/file_index"]) for e in ds.episodes]
    assert where == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert (tmp_path / "v3" / F.VIDEO_PATH.format(video_key="observation.images.top", chunk_index=1,
                                                  file_index=1)).is_file()
    assert [e["source"] for e in ds.episodes] == ["R", "R", "R", "G"]
    assert ds.tasks == {0: "R task 0", 1: "R task 1", 2: "fold the cloth"}
    for i in range(4):
        got = ds.episode(i)
        np.testing.assert_array_equal(got["action"], catalog.episode(i).action)
        assert got["frames"]["observation.images.wrist_left"].shape == (catalog.episodes[i].num_steps, 16, 16, 3)
        assert got["index"][0] == ds.episodes[i]["dataset_from_index"]


def test_bad_options_and_inputs_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="crf: must be in"):
        ExportOptions(crf=99)
    with pytest.raises(ValueError, match="vcodec: 'nope'"):
        ExportOptions(vcodec="nope")
    with pytest.raises(ValueError, match="video_file_mb"):
        ExportOptions(video_file_mb=0)
    write_store(tmp_path / "a", "R", [3], cameras=("top",), hw=(16, 16))
    write_store(tmp_path / "b", "G", [3], cameras=("top", "wrist_left"), hw=(16, 16))
    with pytest.raises(EpisodeFormatError, match=r"episode_000000: cameras \['top', 'wrist_left'\] differ"):
        export_lerobot(EpisodeCatalog.open([tmp_path / "a", tmp_path / "b"]), tmp_path / "x", progress=False)
    write_store(tmp_path / "odd", "R", [3], cameras=("top",), hw=(15, 16))
    with pytest.raises(EpisodeFormatError, match="even height and width"):
        export_lerobot(EpisodeCatalog.open([tmp_path / "odd"]), tmp_path / "y", progress=False)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "f").write_text("x")
    with pytest.raises(FileExistsError, match="out: .* not empty"):
        export_lerobot(EpisodeCatalog.open([tmp_path / "a"]), tmp_path / "full", progress=False)


def test_reader_rejects_inconsistent_meta(tmp_path):
    write_store(tmp_path / "r", "R", [4, 3], cameras=("top",), hw=(16, 16))
    export_lerobot(EpisodeCatalog.open([tmp_path / "r"]), tmp_path / "v3", progress=False)
    info_path = tmp_path / "v3" / F.INFO_PATH
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps(info | {"total_frames": 99}))
    with pytest.raises(LeRobotFormatError, match="total_frames"):
        LeRobotV3(tmp_path / "v3")
    info_path.write_text(json.dumps(info | {"codebase_version": "v2.1"}))
    with pytest.raises(LeRobotFormatError, match="codebase_version: expected 'v3.0'"):
        LeRobotV3(tmp_path / "v3")


def test_export_command_line(tmp_path):
    write_store(tmp_path / "r", "R", [4], cameras=("top",), hw=(16, 16))
    cmd = [sys.executable, "-m", "training.data", "export", str(tmp_path / "r"), "--out", str(tmp_path / "v3")]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["frames"] == 4 and len(LeRobotV3(tmp_path / "v3")) == 1
    again = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "out: " in again.stderr and "not empty" in again.stderr


def test_image_stats_from_histograms_equal_stats_of_the_pixels():
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 256, (3, 7, 5, 3), np.uint8), rng.integers(40, 90, (2, 7, 5, 3), np.uint8)
    pooled = F.image_stats(F.pixel_histogram(a) + F.pixel_histogram(b), 5)  # histograms of two episodes add up
    direct = F.array_stats(np.concatenate([a, b]).reshape(-1, 3) / 255.0)
    for k, v in direct.items():
        if k != "count":
            np.testing.assert_allclose(pooled[k].reshape(3), v, rtol=1e-9, atol=1e-12, err_msg=k)
    assert pooled["count"].tolist() == [5] and pooled["mean"].shape == (3, 1, 1)
    with pytest.raises(ValueError, match="frames: expected uint8"):
        F.pixel_histogram(np.zeros((2, 4, 4), np.uint8))
