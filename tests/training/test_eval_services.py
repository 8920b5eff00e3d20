"""The services evaluator (router, robot_sim and inference as real processes over Zenoh) runs a short episode of
an untrained test-tiny checkpoint; the CLI writes eval.json / eval.md, prints one JSON line last and refuses bad
arguments with a message naming the flag."""

from __future__ import annotations

import json

import pytest

from training.eval.__main__ import main
from training.eval.report import episode_record
from training.eval.services import ServicesEvaluator, ServicesOptions, score_by
from tests.training.eval_rig import CAMERA_HW, one_thread, tiny_checkpoint  # noqa: F401 (fixture)

pytest.importorskip("mujoco")


def test_a_subtask_latched_after_the_budget_does_not_count():
    status = {"subtasks": {"a": True, "b": True}, "done_step": {"a": 5, "b": 40}, "points": {"a": 4, "b": 6},
              "diagnostics": {"d_m": 0.1}}
    got = score_by(status, 30)  # the poll landed at step 40; the budget ended at 30
    assert got["score"] == 4 and got["success"] is False and got["subtasks"] == {"a": True, "b": False}
    assert got["done_step"] == {"a": 5}
    assert episode_record(1, got, 30, 0.5)["done_step"] == {"a": 5}
    assert score_by(status, 40)["success"] is True


def test_services_evaluator_short_episode_through_real_processes(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    opts = ServicesOptions(max_steps=30, device="cpu")
    with ServicesEvaluator(ckpt, "pick_place", options=opts) as ev:
        report = ev.run([100000])
    assert ev.exit_codes == {"inference": 0, "robot_sim": 0, "router": 0}  # all stopped cleanly on SIGTERM
    ep = report["episodes"][0]
    assert report["evaluator"] == "services" and report["policy_id"] == "tiny-untrained"
    assert ep["seed"] == 100000 and ep["steps"] == 30 and 0 <= ep["score"] <= 10
    assert set(ep["subtasks"]) == {"grasp_lift", "place"}
    assert report["settings"]["image_hw"] == list(CAMERA_HW)
    # the end state through the episode API: an untrained policy has not carried the block anywhere near the pad
    assert set(ep["diagnostics"]) == {"block_to_pad_m", "block_height_m", "block_touched"}
    assert ep["diagnostics"]["block_height_m"] < 0.05


def test_two_stacks_side_by_side_each_drive_episodes_and_the_journal_keeps_them_apart(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    opts = ServicesOptions(max_steps=30, device="cpu")
    seen: list[int] = []
    with ServicesEvaluator(ckpt, "pick_place", options=opts) as ev:
        report = ev.run([100000, 100001, 100002], progress=lambda k, n, r: seen.append(r["seed"]),
                        journal_dir=tmp_path / "ev", workers=2)
        alone = ev.run([100000], journal_dir=tmp_path / "ev")  # one stack: another timing, its own key
    assert report["seeds"] == [100000, 100001, 100002] and sorted(seen) == report["seeds"]
    assert all(e["steps"] == 30 for e in report["episodes"]) and report["settings"]["parallel_stacks"] == 2
    assert "parallel_stacks" not in alone["settings"]
    lines = [json.loads(ln) for ln in (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()]
    assert len(lines) == 4 and sum("parallel_stacks" in ln["key"]["settings"] for ln in lines) == 3


def test_cli_expert_writes_the_report_and_prints_json_last(tmp_path, capsys, one_thread):
    assert main(["--expert", "--task", "pick_place", "--episodes", "2", "--max-steps", "20", "--objects",
                 "unseen", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    line = json.loads(out.out.strip().splitlines()[-1])
    progress = [ln for ln in out.err.splitlines() if ln.startswith("[eval]")]  # one line per finished episode
    assert [p.split(":")[0] for p in progress] == ["[eval] 1/2 seed 100000", "[eval] 2/2 seed 100001"]
    assert line["evaluator"] == "lockstep" and line["objects"] == "unseen" and line["episodes_n"] == 2
    report = json.loads((tmp_path / "eval.json").read_text())
    assert report["seeds"] == [100000, 100001] and report["episodes"][0]["steps"] == 20
    md = (tmp_path / "eval.md").read_text()
    assert "| 100000 |" in md and "success rate" in md and "lockstep" in md


@pytest.mark.parametrize("argv, message", [
    (["--expert", "--evaluator", "services"], "--expert: the scripted expert runs in the lock-step"),
    (["--checkpoint", "/no/such.safetensors"], "--checkpoint: /no/such.safetensors does not exist"),
    (["--expert", "--episodes", "0"], "--episodes: must be >= 1"),
    (["--expert", "--objects", "novel"], "--objects: invalid choice"),
    (["--expert", "--torch-threads", "0"], "--torch-threads: must be >= 1, got 0"),
    (["--expert", "--torch-threads", "two"], "--torch-threads: must be an integer >= 1, got 'two'"),
    (["--expert", "--task", "fly"], "--task: invalid choice"),
    ([], "one of the arguments --checkpoint --expert is required"),
])
def test_cli_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and message in capsys.readouterr().err
