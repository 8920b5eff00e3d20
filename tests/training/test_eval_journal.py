"""Resumable evaluation: the journal keeps every finished episode under the key of what was evaluated, a rerun reuses
exactly the matching seeds (a lock-step episode does not depend on the episodes run before it), a torn line or
another checkpoint's lines are not reused, and ``training.eval.merge`` joins pieces of one evaluation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from training.eval import LockstepEvaluator, LockstepOptions
from training.eval.__main__ import main as eval_main
from training.eval.journal import JOURNAL, EvalJournal, checkpoint_sha256, eval_key, set_aside
from training.eval.merge import load_report, main as merge_main, merge_reports
from training.eval.report import summary, write_report
from tests.training.eval_rig import one_thread, tiny_checkpoint  # noqa: F401 (fixture)

pytest.importorskip("mujoco")
OPTS = LockstepOptions(max_steps=8, latency_ticks=2)


def _ep(seed, score=4, success=False):
    return {"seed": seed, "score": score, "success": success, "steps": 10, "subtasks": {"a": score > 0},
            "wall_s": 1.5}


def _strip(ep):
    return {k: v for k, v in ep.items() if k != "wall_s"}


def test_journal_reloads_its_key_only_and_survives_a_torn_line(tmp_path):
    key, other = eval_key("lockstep", "open_box", "seen", "ab", "p", {"x": (1, 2)}), eval_key(
        "lockstep", "open_box", "seen", "cd", "p", {"x": [1, 2]})
    assert key["settings"] == {"x": [1, 2]}  # through JSON: a reloaded key compares equal
    j = EvalJournal(tmp_path, key)
    j.add(_ep(1))
    EvalJournal(tmp_path, other).add(_ep(2, 7))
    with open(tmp_path / JOURNAL, "a") as f:
        f.write('{"key": {"evaluator": "lock')  # a kill mid-write
    again = EvalJournal(tmp_path, key)
    assert again.get(1) == _ep(1) and again.get(2) is None
    assert again.other_key_lines == 1 and again.torn_lines == 1
    again.add(_ep(3, 10, True))  # appended on a line of its own, not glued to the torn one
    third = EvalJournal(tmp_path, key)
    assert sorted(third.episodes) == [1, 3] and third.torn_lines == 1
    with pytest.raises(ValueError, match="episode: not an episode record"):
        j.add({"seed": 4})
    assert set_aside(tmp_path).name == f"{JOURNAL}.1" and EvalJournal(tmp_path, key).episodes == {}


def test_a_rerun_reuses_the_journalled_seeds_and_runs_only_the_missing_ones(tmp_path, one_thread):
    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    with LockstepEvaluator(str(ckpt), "open_box", options=OPTS, device="cpu") as ev:
        first = ev.run([100000, 100001], journal_dir=tmp_path / "ev")
    assert first["checkpoint_sha256"] == checkpoint_sha256(ckpt)
    ran: list[int] = []
    with LockstepEvaluator(str(ckpt), "open_box", options=OPTS, device="cpu") as ev:
        alone = ev.run([100001])["episodes"][0]  # the same seed with nothing run before it
        inner = ev.episode
        ev.episode = lambda seed: ran.append(seed) or inner(seed)
        widened = ev.run([100000, 100001, 100002], journal_dir=tmp_path / "ev")
    assert _strip(alone) == _strip(first["episodes"][1])  # order and company do not change an episode
    assert ran == [100002]
    assert widened["episodes"][:2] == first["episodes"] and widened["seeds"] == [100000, 100001, 100002]
    with LockstepEvaluator(str(ckpt), "open_box", options=LockstepOptions(max_steps=9, latency_ticks=2),
                           device="cpu") as ev:
        ran.clear()
        inner = ev.episode
        ev.episode = lambda seed: ran.append(seed) or inner(seed)
        ev.run([100000], journal_dir=tmp_path / "ev")
    assert ran == [100000]  # other settings: nothing reused
    with LockstepEvaluator(_still_policy(), "open_box", options=OPTS) as ev:
        with pytest.raises(ValueError, match="journal_dir: only a checkpoint file"):
            ev.run([100000], journal_dir=tmp_path / "mem")


def _still_policy():
    from shared import action_layout as al
    from training.eval import BatchPolicy
    return BatchPolicy(lambda b: np.tile(al.REST, (al.HORIZON, 1)), cameras=("top",), camera_hw=(48, 64),
                       input_hw=(48, 64))


def test_cli_resumes_and_fresh_sets_the_journal_aside(tmp_path, capsys, one_thread):
    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    base = ["--checkpoint", str(ckpt), "--task", "pick_place", "--max-steps", "6", "--out", str(tmp_path / "e"),
            "--device", "cpu"]
    assert eval_main(base + ["--episodes", "1"]) == 0
    assert eval_main(base + ["--episodes", "2"]) == 0
    err = capsys.readouterr().err
    assert "1 episode(s) reusable" in err
    lines = (tmp_path / "e" / JOURNAL).read_text().splitlines()
    assert [json.loads(x)["episode"]["seed"] for x in lines] == [100000, 100001]
    assert eval_main(base + ["--episodes", "1", "--fresh"]) == 0
    assert (tmp_path / "e" / f"{JOURNAL}.1").is_file()
    assert len((tmp_path / "e" / JOURNAL).read_text().splitlines()) == 1


def _report(tmp_path, name, seeds, ckpt, settings=None, scores=None):
    eps = [_ep(s, (scores or {}).get(s, 4)) for s in seeds]
    r = summary("lockstep", eps, task="open_box", objects="seen", checkpoint=str(ckpt), policy_id="p",
                settings=settings or {"max_steps": None}, wall_s=10.0)
    r.pop("checkpoint_sha256")  # as reports written before they carried it
    write_report(r, tmp_path / name)
    return tmp_path / name


def test_merge_joins_pieces_of_one_evaluation_and_names_what_differs(tmp_path, capsys):
    ckpt = tmp_path / "policy.safetensors"
    ckpt.write_bytes(b"weights")
    a = _report(tmp_path, "a", [100000, 100001], ckpt, scores={100000: 10})
    b = _report(tmp_path, "b", [100003, 100002], ckpt)
    assert merge_main([str(a), str(b / "eval.json"), "--out", str(tmp_path / "m")]) == 0
    merged = json.loads((tmp_path / "m" / "eval.json").read_text())
    assert merged["seeds"] == [100000, 100001, 100002, 100003] and merged["mean_score"] == 5.5
    assert merged["checkpoint_sha256"] == checkpoint_sha256(ckpt) and merged["wall_s"] == 20.0
    key = eval_key("lockstep", "open_box", "seen", checkpoint_sha256(ckpt), "p", {"max_steps": None})
    assert sorted(EvalJournal(tmp_path / "m", key).episodes) == merged["seeds"]  # the eval step reuses them
    c = _report(tmp_path, "c", [100004], ckpt, settings={"max_steps": 5})
    with pytest.raises(ValueError, match="settings: "):
        merge_reports([load_report(a), load_report(c)])
    d = _report(tmp_path, "d", [100001], ckpt, scores={100001: 7})
    with pytest.raises(ValueError, match="seed 100001: two different results"):
        merge_reports([load_report(a), load_report(d)])
    other = tmp_path / "other.safetensors"
    other.write_bytes(b"other weights")
    e = _report(tmp_path, "e", [100009], other)
    with pytest.raises(ValueError, match="checkpoint_sha256"):
        merge_reports([load_report(a), load_report(e)])
    ckpt.unlink()
    with pytest.raises(SystemExit):
        merge_main([str(a), "--out", str(tmp_path / "n")])
    assert "not found to identify it" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not a readable eval report"):
        load_report(tmp_path / "nowhere")
