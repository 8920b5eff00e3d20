"""DAgger recorder: a recorded takeover reads back whole, bad input names the field and loses nothing, abort and
the context manager, and a recorder process killed with SIGKILL mid-episode leaves earlier episodes intact."""

from __future__ import annotations

import random
import subprocess
import sys
import time

import numpy as np
import pytest

from services.teleop.packet import OperatorPacket
from services.teleop.recorder import DaggerRecorder, RecordError, load_signals
from shared import codec
from shared.episodes import EpisodeFormatError, EpisodeStore
from shared.messages import Observation
from tests.conftest import REPO, spawn, wait_line
from tests.teleop.helpers import MS, T0, packet, side


def _obs(t: int, robot: str = "r0", cams=("top", "wrist_left"), wire: bool = True) -> Observation:
    """Observation t; through the codec (as a subscriber gets it: JPEG bytes kept) unless ``wire`` is False."""
    rng = np.random.default_rng(t)
    yy, xx = np.mgrid[0:24, 0:32]
    imgs = {c: np.stack([xx * 8, yy * 10, xx + yy + 3 * t + i], -1).astype(np.uint8) for i, c in enumerate(cams)}
    obs = Observation.create(robot_id=robot, step=t, seq=500 + t, stamp_ns=T0 + t * 33 * MS, q=rng.uniform(-1, 1, 24),
                             dq=rng.uniform(-2, 2, 24), last_command=np.zeros(24), images=imgs, mode="teleop",
                             instruction="open the box")
    return codec.decode(codec.encode(obs), Observation) if wire else obs


def _pkt(t: int):
    return packet(40 + t, T0 + t * 11 * MS, left=side((0.3, 0.2, 1.0 + t / 100), name="left"),
                  right=side((0.3, -0.2, 1.0), (0.0, 1.0, 0.0, 0.0), tracked=t % 3 != 0, fingers=(t / 20, 0.5),
                             name="right"),
                  buttons={"engage": 1.0, "trigger": t / 10} if t % 2 else None)


def _take(rec: DaggerRecorder, n: int = 10, **end) -> tuple[list, np.ndarray, list, int | None]:
    obs, cmds, pkts = [_obs(t) for t in range(n)], np.linspace(0, 1, n * 24).reshape(n, 24), []
    rec.begin("r0", "op1", "open the box", "open_box", seed=7, extra_meta={"policy_id": "pi0-test"})
    for t in range(n):
        pkts.append(None if t == 4 else _pkt(t))
        rec.add(obs[t], cmds[t], pkts[t], intervention=t >= 2)
    return obs, cmds, pkts, rec.end(**(end or {"success": True, "reason": "released"}))


def test_a_recorded_takeover_reads_back_whole(tmp_path):
    rec = DaggerRecorder(tmp_path / "ds")
    obs, cmds, pkts, index = _take(rec)
    ep = rec.store.load(index)
    assert index == 0 and len(ep) == 10 and ep.source == "R"
    m = ep.meta
    assert m["intervention"] is True and m["intervention_steps"] == 8 and m["recorder"] == "dagger"
    assert (m["robot_id"], m["operator_id"], m["reason"], m["success"]) == ("r0", "op1", "released", True)
    assert (m["task"], m["seed"], m["instruction"], m["policy_id"]) == ("open_box", 7, "open the box", "pi0-test")
    np.testing.assert_array_equal(ep.q, np.stack([o.q for o in obs]))
    np.testing.assert_array_equal(ep.dq, np.stack([o.dq for o in obs]))
    np.testing.assert_array_equal(ep.action, cmds.astype(np.float32))
    assert ep.intervention.tolist() == [False, False] + [True] * 8
    assert ep.stamp_ns.tolist() == [o.header.stamp_ns for o in obs] and ep.cameras == ("top", "wrist_left")
    for t in (0, 9):  # the JPEG bytes as they came off the wire: no second lossy encode
        for cam in ep.cameras:
            assert ep.frame_path(cam, t).read_bytes() == obs[t].images.encoded(cam).data
    sig = load_signals(ep)
    assert len(sig) == 10 and sig.operator_id == "op1" and sig.obs_seq.tolist() == list(range(500, 510))
    assert sig.has_packet.tolist() == [t != 4 for t in range(10)]
    for t, p in enumerate(pkts):
        back = sig.packet(t)
        if p is None:
            assert back is None and sig.seq[t] == -1 and np.isnan(sig.pos["left"][t]).all()
            assert sig.buttons[t] is None and not sig.tracked["right"][t]
            continue
        assert (back.seq, back.device_ns, back.arrival_ns, back.stream, back.transport) == (
            p.seq, p.device_ns, p.arrival_ns, p.stream, p.transport)
        assert sig.arrival_ns[t] == p.arrival_ns and dict(back.buttons) == dict(p.buttons)
        for s in ("left", "right"):
            a, b = p.side(s), back.side(s)
            np.testing.assert_array_equal(b.position, a.position)
            np.testing.assert_array_equal(b.quat_wxyz, a.quat_wxyz)
            np.testing.assert_array_equal(b.fingers, a.fingers)
            assert b.tracked == a.tracked == sig.tracked[s][t]


def test_in_process_observations_and_a_camera_subset(tmp_path):
    rec = DaggerRecorder(tmp_path, cameras=("top",))
    with rec.begin("r0", "op1", "", "pick_place"):
        rec.add(_obs(0, wire=False), np.zeros(24), _pkt(0))
        with pytest.raises(RecordError, match=r"obs.images.top: missing"):
            rec.add(_obs(1, cams=("wrist_left",), wire=False), np.zeros(24), _pkt(1))
    ep = rec.store.load(0)
    assert ep.cameras == ("top",) and len(ep) == 1 and ep.meta["success"] is None
    assert np.abs(ep.frame("top", 0).astype(int) - _obs(0, wire=False).images["top"]).mean() < 4


def test_bad_input_names_the_field_and_loses_nothing_recorded_before(tmp_path):
    rec = DaggerRecorder(tmp_path)
    _take(rec, 5)
    rec.begin("r0", "op1", "lift", "lift")
    for t in range(3):
        rec.add(_obs(t), np.full(24, t), _pkt(t))
    bad_nan = np.zeros(24)
    bad_nan[3] = np.nan
    for args, match in [((_obs(3), np.zeros(23), _pkt(3)), r"command: must have shape \(24,\), got \(23,\)"),
                        ((_obs(3), bad_nan, _pkt(3)), r"command: contains NaN or Inf at \['left_joint4'\]"),
                        ((_obs(3), "fast", None), r"command: "),
                        ((_obs(3, robot="r9"), np.zeros(24), None), r"obs.robot_id: 'r9'"),
                        (({"q": 1}, np.zeros(24), None), r"obs: expected an Observation"),
                        ((_obs(3), np.zeros(24), "pkt"), r"packet: expected an OperatorPacket"),
                        ((_obs(3), np.zeros(24), _pkt(3), "yes"), r"intervention: expected"),
                        ((_obs(3, cams=("top",)), np.zeros(24), None), r"cameras"),
                        ]:
        with pytest.raises((RecordError, EpisodeFormatError), match=match):
            rec.add(*args)
    other = OperatorPacket("op2", 3, T0, T0, side(name="left"), side(name="right"))
    with pytest.raises(RecordError, match="packet.operator_id: 'op2'"):
        rec.add(_obs(3), np.zeros(24), other)
    with pytest.raises(RecordError, match="success"):
        rec.end("yes")
    assert len(rec) == 3 and rec.recording
    rec.add(_obs(3), np.full(24, 3), _pkt(3))
    assert rec.end(False, "tracking lost") == 1
    first, second = rec.store.load(0), rec.store.load(1)
    assert len(first) == 5 and len(load_signals(first)) == 5
    assert second.action[:, 0].tolist() == [0, 1, 2, 3] and load_signals(second).seq.tolist() == [40, 41, 42, 43]
    assert second.meta["success"] is False and second.meta["reason"] == "tracking lost"
    for kwargs, match in [(dict(robot_id="r 0"), "robot_id"), (dict(extra_meta={"source": "HB"}), "extra_meta.source"),
                          (dict(extra_meta={"x": object()}), "extra_meta: must be JSON"), (dict(seed=1.5), "seed")]:
        with pytest.raises(RecordError, match=match):
            rec.begin(**{"robot_id": "r0", "operator_id": "op1", "instruction": "", "task": "", **kwargs})
    assert not rec.recording and rec.store.partial_episodes() == []


def test_abort_discards_and_context_exits_commit_or_keep_aside(tmp_path):
    rec = DaggerRecorder(tmp_path)
    with pytest.raises(RuntimeError, match="begin"):
        rec.add(_obs(0), np.zeros(24), None)
    rec.begin("r0", "op1", "", "t")
    with pytest.raises(RuntimeError, match="already being recorded"):
        rec.begin("r0", "op1", "", "t")
    rec.add(_obs(0), np.zeros(24), _pkt(0))
    assert rec.abort() and not rec.abort() and len(rec.store) == 0 and rec.store.partial_episodes() == []
    rec.begin("r0", "op1", "", "t")
    assert rec.end(True) is None and len(rec.store) == 0  # a takeover without a tick: nothing to learn from
    with rec:
        rec.begin("r0", "op1", "", "t").add(_obs(0), np.zeros(24), None)
    assert rec.store.load(0).meta["reason"] == "recorder closed"
    with pytest.raises(KeyError):
        with rec.begin("r0", "op1", "", "t"):
            rec.add(_obs(0), np.zeros(24), None)
            raise KeyError("teleop loop crashed")
    assert len(rec.store) == 1 and len(rec.store.partial_episodes()) == 1 and not rec.recording
    with pytest.raises(RecordError, match="fps"):
        DaggerRecorder(tmp_path, fps=90)


def test_a_recorder_killed_mid_episode_leaves_every_committed_episode_loadable(tmp_path):
    root = tmp_path / "ds"
    rnd = random.Random(0)
    for attempt in range(3):  # a different moment each time, on the same dataset
        proc = spawn("tests.teleop.recorder_proc", str(root))
        try:
            for _ in range(2):
                wait_line(proc, "COMMITTED")
            k = int(wait_line(proc, "BEGIN").split()[1])
            wait_line(proc, f"STEP {k} {rnd.randrange(20)}\n")
            time.sleep(rnd.uniform(0.0, 0.01))
        finally:
            proc.kill()
            proc.wait()
        store = EpisodeStore(root)
        indices = store.episode_indices()
        assert len(indices) >= 2 * (attempt + 1) and indices == list(range(len(indices)))
        for ep in store:
            k = int(ep.q[0, 0])
            assert len(ep) == 20 and ep.meta["seed"] == k and ep.meta["instruction"] == f"ep {k}"
            assert ep.action[:, 1].tolist() == list(range(20)) and ep.intervention.tolist() == [True, False] * 10
            assert ep.frame("top", 19).mean() == pytest.approx(k % 250, abs=1)
            sig = load_signals(ep)
            assert sig.seq.tolist() == [-1 if t == 7 else 1000 * k + t for t in range(20)]
        assert 1 <= len(store.partial_episodes()) <= attempt + 1  # the killed one, aside, never read as an episode


def test_the_recorder_imports_no_transport_or_simulator():
    code = ("import sys, services.teleop.recorder\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'zenoh', 'fastapi', 'uvicorn', 'mujoco', 'torch'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
