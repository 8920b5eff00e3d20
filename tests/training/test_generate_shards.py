"""Sharded generation into one store: concurrent shard processes (and Ray tasks on a local two-worker cluster) write
every job's episodes exactly once; a generator killed with SIGKILL leaves its committed episodes intact, and
running it again finishes the rest without redoing any; a job is the same wherever it runs (seeded end to end)."""

from __future__ import annotations

import json
import os
import signal
from collections import Counter

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from shared.episodes import EpisodeStore  # noqa: E402
from tests.conftest import eventually, spawn  # noqa: E402
from training.data.generate.shards import EMPTY_DIR, Shard, pending, run_local, run_shard, shard_argv  # noqa: E402
from training.data.generate.sources import GenConfig, run_job  # noqa: E402

TINY = GenConfig(hw=(24, 32), defects=False, primitives=("push",))  # the shortest primitive, tiny images


def jobs_in(store: EpisodeStore) -> Counter:
    """(index, segment) -> how many committed episodes carry it; empty jobs count as segment -1."""
    c = Counter()
    for p in store.episodes_dir.glob("episode_*"):
        m = json.loads((p / "meta.json").read_text())
        c[(m["job"]["index"], m["segment"])] += 1
    for p in (store.root / EMPTY_DIR).glob("*.json"):
        c[(json.loads(p.read_text())["index"], -1)] += 1
    return c


def assert_exactly_once(root, n: int) -> None:
    store = EpisodeStore(root)
    c = jobs_in(store)
    assert set(c.values()) == {1}, c  # nothing twice
    assert {i for i, _ in c} == set(range(n)), c  # every job
    assert pending(store, "HB", "broad", range(n)) == []
    for ep in store:  # committed episodes are whole
        assert len(ep) == ep.meta["num_steps"] > 0 and ep.frame("ego", len(ep) - 1).shape == (24, 32, 3)


def test_shards_partition_the_jobs():
    assert Shard.parse("1/3").indices(8) == [1, 4, 7]
    assert sorted(sum((Shard(i, 3).indices(8) for i in range(3)), [])) == list(range(8))
    for bad in ("3/3", "1", "a/b", "0/0"):
        with pytest.raises(ValueError, match="shard"):
            Shard.parse(bad)
    assert "--shard" in shard_argv("/x", "HB", "broad", 4, Shard(1, 2), TINY)


def test_two_shard_processes_write_every_job_exactly_once(tmp_path):
    assert run_local(tmp_path, "HB", "broad", 4, workers=2, cfg=TINY, progress=False) == [0, 0]
    assert_exactly_once(tmp_path, 4)
    again = run_shard(tmp_path, "HB", "broad", 4, Shard(0, 1), TINY, progress=False)
    assert again["jobs"] == 0 and again["skipped"] == 4


def test_sigkill_mid_generation_leaves_earlier_episodes_intact(tmp_path):
    argv = shard_argv(tmp_path, "HB", "broad", 3, Shard(0, 1), TINY, progress=False)[3:]  # after "python -m mod"
    proc = spawn("training.data.generate", *argv)
    store = EpisodeStore(tmp_path)
    eventually(lambda: len(store) >= 1 or proc.poll() is not None, 90, "a first committed episode")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = {p.name: (p / "meta.json").read_text() for p in store.episodes_dir.glob("episode_*")}
    assert first and all(len(ep) == ep.meta["num_steps"] for ep in store)
    summary = run_shard(tmp_path, "HB", "broad", 3, Shard(0, 1), TINY, progress=False)
    assert summary["skipped"] >= 1
    assert_exactly_once(tmp_path, 3)
    assert all((store.episodes_dir / k / "meta.json").read_text() == v for k, v in first.items())  # untouched


def test_ray_tasks_on_a_local_two_worker_cluster(tmp_path):
    pytest.importorskip("ray")
    from training.data.generate.ray_engine import run_ray  # noqa: PLC0415 (optional engine)

    results = run_ray(tmp_path, "HB", "broad", 2, shards=2, cfg=TINY, num_cpus=2)
    assert [r["returncode"] for r in results] == [0, 0], [r["stderr_tail"] for r in results]
    assert_exactly_once(tmp_path, 2)


def test_a_job_makes_the_same_episodes_wherever_it_runs(tmp_path):
    """Seeded end to end (scene, person, tracker, defects, curation, retargeting, JPEG): a redone job is the same."""
    runs = []
    for k in range(2):
        store = EpisodeStore(tmp_path / str(k))
        run_job(store, "HB", "broad", 1, TINY)
        runs.append([(ep.action, ep.frames("ego"), ep.instruction[0]) for ep in store])
    assert runs[0] and len(runs[0]) == len(runs[1])
    for a, b in zip(*runs):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]
