"""``python -m training.data stats``: the dataset table (episodes, hours, frames, instructions, object categories,
head rotation) per source and in total."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.conftest import REPO
from tests.training.synthetic_store import write_store
from training.data.catalog import EpisodeCatalog
from training.data.stats_table import cumulative_rotation_deg_per_s, dataset_table, to_markdown


def yaw_quats(deg: np.ndarray) -> np.ndarray:
    h = np.radians(deg) / 2
    return np.stack([np.cos(h), np.zeros_like(h), np.zeros_like(h), np.sin(h)], axis=1)


def test_cumulative_rotation_of_known_motions():
    t = np.arange(10) / 10.0
    deg, dur = cumulative_rotation_deg_per_s(yaw_quats(np.arange(10) * 10.0), t)  # 9 steps of 10 deg in 0.9 s
    assert deg == pytest.approx(90.0) and dur == pytest.approx(0.9)
    back_and_forth = yaw_quats(np.array([0.0, 30.0, 0.0, 30.0]))  # cumulative, not net: 90 deg
    assert cumulative_rotation_deg_per_s(-back_and_forth, np.arange(4.0))[0] == pytest.approx(90.0)  # sign-free
    with pytest.raises(ValueError, match="head_quat"):
        cumulative_rotation_deg_per_s(np.zeros((3, 3)), np.arange(3.0))


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    root = tmp_path_factory.mktemp("stats")
    write_store(root / "hb", "HB", [30, 60], cameras=("top",), hw=(16, 16), instructions=["a", "b"],
                meta_extra={"objects": [{"category": "cup"}, {"shape": "box"}], "head_rotation_deg": 16.0})
    write_store(root / "ht", "HT", [30], cameras=("top",), hw=(16, 16), instructions=["a"],
                meta_extra={"recording": {"object_categories": ["cup", "lid"]}})  # as the converter keeps it
    # HT's only episode has raw head orientations beside its steps: 30 steps turning 0.5 deg each (the video
    # clock 1/30 s apart) = 15 deg/s
    ht_ep = next((root / "ht" / "episodes").glob("episode_*"))
    quats = pa.array(yaw_quats(np.arange(30) * 0.5).tolist(), pa.list_(pa.float64(), 4))
    pq.write_table(pa.table({"video_t": np.arange(30) / 30, "head_quat": quats}), ht_ep / "signals.parquet")
    write_store(root / "r", "R", [90], cameras=("top",), hw=(16, 16), instructions=["c"])
    return [root / "hb", root / "ht", root / "r"]


def test_table_per_source_and_total(stores):
    table = dataset_table(EpisodeCatalog.open(stores))
    hb, ht, r, tot = table["sources"]["HB"], table["sources"]["HT"], table["sources"]["R"], table["total"]
    assert list(table["sources"]) == ["HB", "HT", "R"]
    assert (hb["episodes"], hb["frames"], hb["unique_instructions"], hb["object_categories"]) == (2, 90, 2, 2)
    assert hb["hours"] == pytest.approx(90 / 30 / 3600)
    assert hb["head_rotation_deg_per_s"] == pytest.approx(32.0 / 3.0)  # 2 x 16 deg over 1 s + 2 s
    assert ht["head_rotation_deg_per_s"] == pytest.approx(15.0)  # from the raw signals (29 x 0.5 deg in 29/30 s)
    assert r["head_rotation_deg_per_s"] is None and r["object_categories"] == 0
    assert (tot["episodes"], tot["frames"], tot["unique_instructions"], tot["object_categories"]) == (4, 210, 3, 3)
    assert tot["head_rotation_deg_per_s"] == pytest.approx((32.0 + 14.5) / (3.0 + 29 / 30))
    md = to_markdown(table)
    assert "| R | 1 | 0.001 | 90 | 1 | 0 | N/A |" in md and md.splitlines()[-1].startswith("| Total | 4 |")


def test_cli_prints_markdown_and_writes_json(stores, tmp_path):
    out = tmp_path / "table.json"
    proc = subprocess.run([sys.executable, "-m", "training.data", "stats", *map(str, stores), "--json", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "| Source | Episodes | Hours |" in proc.stdout and "| HT | 1 |" in proc.stdout
    assert json.loads(out.read_text())["total"]["frames"] == 210


def test_cli_bad_arguments_name_the_field(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "training.data", *a], cwd=REPO, capture_output=True,
                                    text=True, timeout=60)
    bad_store = run("stats", str(tmp_path / "nowhere"))
    assert bad_store.returncode == 2 and "stores: no episode dataset at" in bad_store.stderr
    unknown = run("frobnicate")
    assert unknown.returncode == 2 and "unknown command 'frobnicate'; valid: stats, export" in unknown.stderr


def test_dataset_tools_import_no_training_framework():
    code = ("import sys, training.data.__main__, training.data.lerobot_read; "
            "print(sorted(m for m in ('torch', 'mujoco', 'zenoh') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stdout + proc.stderr
