"""Episode storage: round trip, validation, and a writer killed with SIGKILL mid-episode."""

from __future__ import annotations

import json
import random
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from shared import action_layout as al
from shared.episodes import EpisodeFormatError, EpisodeStore
from tests.conftest import spawn, wait_line


def _record(store, n_steps=12, cams=("top", "wrist_left"), **meta):
    rng = np.random.default_rng(len(store))
    q, a = rng.uniform(-1, 1, (n_steps, 24)), rng.uniform(0, 1, (n_steps, 24))
    base = np.stack(np.mgrid[0:8, 0:8], -1).sum(-1)[..., None] * 8  # smooth: JPEG keeps it close
    imgs = np.stack([np.clip(base + rng.integers(0, 100, 3), 0, 255) for _ in range(n_steps)]).astype(np.uint8)
    with store.begin_episode(source="R", instruction="open the box", task="open_box", seed=5, **meta) as w:
        for t in range(n_steps):
            w.add_step(q=q[t], action=a[t], dq=q[t] * 2, images={c: imgs[t] for c in cams},
                       intervention=t >= n_steps // 2, instruction="lift" if t == 0 else None, stamp_ns=1000 + t)
        w.set_meta(success=True, score=10)
    return q, a, imgs


def test_round_trip_of_everything_stored(tmp_path):
    store = EpisodeStore(tmp_path / "ds")
    q, a, imgs = _record(store, robot_id="r0")
    ep = store.load(0)
    assert len(ep) == 12 and ep.source == "R" and ep.index == 0
    np.testing.assert_allclose(ep.q, q.astype(np.float32))
    np.testing.assert_allclose(ep.action, a.astype(np.float32))
    np.testing.assert_allclose(ep.dq, (q * 2).astype(np.float32))
    assert ep.intervention.tolist() == [False] * 6 + [True] * 6
    assert ep.instruction[0] == "lift" and ep.instruction[1] == "open the box"
    assert ep.stamp_ns.tolist() == list(range(1000, 1012))
    assert ep.meta["task"] == "open_box" and ep.meta["seed"] == 5 and ep.meta["success"] is True
    assert ep.meta["robot_id"] == "r0" and ep.cameras == ("top", "wrist_left")
    frames = ep.frames("top")
    assert frames.shape == (12, 8, 8, 3)
    assert np.abs(frames.astype(int) - imgs).mean() < 4  # JPEG: lossy but the same picture


def test_files_are_open_formats_a_user_can_read_without_this_code(tmp_path):
    store = EpisodeStore(tmp_path / "ds")
    _record(store, cams=("top",))
    d = tmp_path / "ds" / "episodes" / "episode_000000"
    table = pq.read_table(d / "steps.parquet")
    assert table.num_rows == 12 and set(table.column_names) >= {"q", "action", "intervention", "instruction"}
    assert len(table.column("q")[0].as_py()) == 24
    assert json.loads((d / "meta.json").read_text())["source"] == "R"
    info = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert info["action_names"] == list(al.NAMES) and info["fps"] == 30.0
    assert (d / "frames" / "top" / "000011.jpg").read_bytes()[:2] == b"\xff\xd8"


def test_png_frames_are_lossless(tmp_path):
    store = EpisodeStore(tmp_path)
    img = np.random.default_rng(0).integers(0, 255, (9, 7, 3), dtype=np.uint8)
    with store.begin_episode(source="G", image_format="png") as w:
        w.add_step(q=np.zeros(24), action=np.zeros(24), images={"top": img})
    np.testing.assert_array_equal(store.load(0).frame("top", 0), img)


def test_bad_steps_are_refused_and_nothing_earlier_is_touched(tmp_path):
    store = EpisodeStore(tmp_path)
    _record(store)
    with pytest.raises(EpisodeFormatError, match="source"):
        store.begin_episode(source="X")
    w = store.begin_episode(source="HT")
    with pytest.raises(EpisodeFormatError, match=r"q must have shape \(24,\)"):
        w.add_step(q=np.zeros(23), action=np.zeros(24))
    with pytest.raises(EpisodeFormatError, match="NaN"):
        w.add_step(q=np.zeros(24), action=np.full(24, np.nan))
    w.add_step(q=np.zeros(24), action=np.zeros(24), images={"top": np.zeros((4, 4, 3), np.uint8)})
    with pytest.raises(EpisodeFormatError, match="cameras"):
        w.add_step(q=np.zeros(24), action=np.zeros(24))
    with pytest.raises(EpisodeFormatError, match="uint8"):
        w.add_step(q=np.zeros(24), action=np.zeros(24), images={"top": np.zeros((4, 4, 3), np.float32)})
    with pytest.raises(RuntimeError):
        with w:
            raise RuntimeError("recorder crashed")
    assert store.episode_indices() == [0] and len(store.partial_episodes()) == 1
    assert store.discard_partials() == 1 and store.partial_episodes() == []
    with pytest.raises(KeyError, match="have \\[0\\]"):
        store.load(3)


def test_incompatible_dataset_is_refused(tmp_path):
    EpisodeStore(tmp_path)
    info = json.loads((tmp_path / "dataset.json").read_text())
    info["action_names"] = info["action_names"][:-1]
    (tmp_path / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(EpisodeFormatError, match="action layout"):
        EpisodeStore(tmp_path)
    with pytest.raises(FileNotFoundError):
        EpisodeStore(tmp_path / "nothing", create=False)


def test_sigkill_mid_episode_leaves_every_earlier_episode_loadable(tmp_path):
    root = tmp_path / "ds"
    rnd = random.Random(0)
    for attempt in range(3):  # kill at a different moment each time, on the same dataset
        proc = spawn("tests.shared.episode_writer_proc", str(root))
        try:
            for _ in range(3):
                wait_line(proc, "COMMITTED")
            time.sleep(rnd.uniform(0.0, 0.05))
        finally:
            proc.kill()
            proc.wait()
        store = EpisodeStore(root)
        indices = store.episode_indices()
        assert len(indices) >= 3 * (attempt + 1) and indices == list(range(len(indices)))
        seen_k = []
        for ep in store:
            assert len(ep) == 20 and ep.meta["num_steps"] == 20
            k = int(ep.q[0, 0])
            assert (ep.q[:, 0] == k).all() and ep.action[:, 1].tolist() == list(range(20))
            assert ep.instruction[0] == f"ep {k}" and ep.meta["seed"] == k
            assert ep.frame("top", 19).mean() == pytest.approx(k % 250, abs=1)
            seen_k.append(k)
    # the killed, uncommitted episodes are kept aside as partial folders, never read as episodes
    assert all(p.name.startswith(".partial-") for p in store.partial_episodes())


def test_observations_from_the_wire_are_recorded_with_their_original_jpeg_bytes(tmp_path):
    from shared import codec
    from shared.messages import Observation
    from tests.shared.payloads import example_messages

    yy, xx = np.mgrid[0:24, 0:32]
    img = np.stack([xx * 8, yy * 10, xx + yy], -1).astype(np.uint8)
    obs = codec.decode(codec.encode(example_messages()[0].model_copy(update={"images": {"top": img}})), Observation)
    store = EpisodeStore(tmp_path)
    with store.begin_episode(source="R") as w:
        w.add_step(q=obs.q, action=obs.last_command, images=obs.images)
    stored = (store.load(0).frame_path("top", 0)).read_bytes()
    assert stored == obs.images.encoded("top").data
