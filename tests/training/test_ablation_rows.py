"""The ablation runner's bookkeeping: row folder names, sharing only finished stages between rows of one recipe,
stopping at a row that did not finish, and keeping the rows of earlier calls in the table."""

from __future__ import annotations

import json

from training.pipeline import ablation
from training.pipeline.ablation import ROWS, _share, run_ablation, slug
from training.pipeline.config import get_pipeline_config


def _row_run(out, row, stage2_done):
    run = out / slug(row)
    (run / "stage2").mkdir(parents=True)
    (run / "stage2" / "policy.safetensors").write_bytes(b"w")
    (run / "pipeline.json").write_text(json.dumps({"steps": {"stage2": {"step": 10, "done": stage2_done}}}))
    return run


def test_row_folders():
    assert [slug(r) for r in ROWS] == ["r", "r_dagger", "g", "ht_raw_ego", "ht_aligned", "hb_full",
                                       "r_hb_stage_1"]


def test_only_a_finished_stage_is_shared_and_only_within_a_recipe(tmp_path):
    logs: list[str] = []
    _row_run(tmp_path / "a", "R", stage2_done=True)
    target = tmp_path / "a" / "r_dagger"
    target.mkdir()
    _share(tmp_path / "a", "R + DAgger", target, logs.append)
    assert (target / "stage2" / "policy.safetensors").is_file() and "copied from R" in logs[0]
    other = tmp_path / "a" / "g"
    other.mkdir()
    _share(tmp_path / "a", "+ G", other, logs.append)  # another stage-2 recipe: nothing to share
    assert not (other / "stage2").exists()
    _row_run(tmp_path / "b", "R", stage2_done=False)  # stopped half way: never copied
    half = tmp_path / "b" / "r_dagger"
    half.mkdir()
    _share(tmp_path / "b", "R + DAgger", half, logs.append)
    assert not (half / "stage2").exists()


def test_stage_one_is_shared_by_every_row_that_has_one_and_stage_two_only_within_a_recipe(tmp_path):
    logs: list[str] = []
    full = tmp_path / "hb_full"
    for stage in ("stage1", "stage2"):
        (full / stage).mkdir(parents=True)
        (full / stage / "policy.safetensors").write_bytes(stage.encode())
    (full / "pipeline.json").write_text(json.dumps({"steps": {"stage1": {"done": True}, "stage2": {"done": True}}}))
    side = tmp_path / "r_hb_stage_1"
    side.mkdir()
    _share(tmp_path, "R + HB stage 1", side, logs.append)
    assert (side / "stage1" / "policy.safetensors").read_bytes() == b"stage1"
    assert not (side / "stage2").exists()  # its stage 2 is on R only: another recipe
    assert logs == ["ablation: R + HB stage 1: stage1 copied from + HB (full) (the same recipe)"]
    plain = tmp_path / "r"
    plain.mkdir()
    _share(tmp_path, "R", plain, logs.append)  # no stage 1 in R: nothing copied
    assert not any(plain.iterdir())


def test_a_row_that_stops_ends_the_call_and_earlier_rows_stay_in_the_table(tmp_path, monkeypatch):
    calls: list[str] = []

    def fake_pipeline(cfg, task, data_root, run, **kw):  # the pipeline itself has its own end-to-end test
        calls.append(run.name)
        if run.name == "r_dagger":  # the row before is already in the table on disk (a kill now loses nothing)
            written = json.loads((tmp_path / "ablation.json").read_text())
            assert [r["row"] for r in written["rows"]] == ["R", "+ G"]
            return {"steps": {"stage2": {"wall_s": 5.0, "done": False}}, "done": False, "stopped_at": "stage2"}
        return {"steps": {"eval": {"wall_s": 2.0, "success_rate": 0.25, "mean_score": 6.0, "episodes_n": 20,
                                   "evaluator": "lockstep"}}, "done": True}

    monkeypatch.setattr(ablation, "run_pipeline", fake_pipeline)
    cfg = get_pipeline_config("test")
    run_ablation(cfg, "open_box", tmp_path / "data", tmp_path, rows=["+ G"], log=lambda _: None)
    report = run_ablation(cfg, "open_box", tmp_path / "data", tmp_path, rows=["R", "R + DAgger", "+ HT raw ego"],
                          log=lambda _: None)
    assert calls == ["g", "r", "r_dagger"]  # + HT raw ego never started after R + DAgger stopped
    assert [(r["row"], r["done"]) for r in report["rows"]] == [("R", True), ("R + DAgger", False), ("+ G", True)]
    md = (tmp_path / "ablation.md").read_text()
    assert "| + G | 25 % | 11–47 % | 6.00 | 20 | — | — | lockstep | 2 |" in md and "| R + DAgger | — |" in md
    assert json.loads((tmp_path / "ablation.json").read_text()) == report
    other = run_ablation(get_pipeline_config("cpu"), "open_box", tmp_path / "data", tmp_path, rows=["R"],
                         log=lambda _: None)
    assert [r["row"] for r in other["rows"]] == ["R"]  # another config's rows are not mixed in
    seeded = run_ablation(get_pipeline_config("cpu").with_(train_seed=1), "open_box", tmp_path / "data", tmp_path,
                          rows=["+ G"], log=lambda _: None)
    assert [r["row"] for r in seeded["rows"]] == ["+ G"] and seeded["train_seed"] == 1  # nor another seed's
    assert "training seed 1" in (tmp_path / "ablation.md").read_text()


def _eval_json(run, successes):
    (run / "eval").mkdir(parents=True)
    episodes = [{"seed": 100000 + i, "success": ok, "score": 10 if ok else 4} for i, ok in enumerate(successes)]
    (run / "eval" / "eval.json").write_text(json.dumps({"episodes": episodes}))


def _pipeline_that_solves(wins: dict[str, list[bool]]):
    """A stand-in for run_pipeline whose row ``run.name`` solves the seeds ``wins[run.name]`` marks."""

    def fake_pipeline(cfg, task, data_root, run, **kw):
        _eval_json(run, wins[run.name])
        k = sum(wins[run.name])
        return {"steps": {"eval": {"wall_s": 1.0, "success_rate": k / 20, "mean_score": 4 + 6 * k / 20,
                                   "episodes_n": 20, "evaluator": "lockstep"}}, "done": True}

    return fake_pipeline


def test_the_table_gives_intervals_and_paired_tests_from_each_rows_episodes(tmp_path, monkeypatch):
    # R solves seeds 0-2, + G seeds 0, 1 and 3-9: + G alone solved 7, R alone 1 -> McNemar p = 2 * 9 / 256 = 0.0703
    wins = {"r": [i < 3 for i in range(20)], "g": [i != 2 and i < 10 for i in range(20)]}

    monkeypatch.setattr(ablation, "run_pipeline", _pipeline_that_solves(wins))
    report = run_ablation(get_pipeline_config("test"), "open_box", tmp_path / "data", tmp_path, rows=["R", "+ G"],
                          log=lambda _: None)
    assert [len(r["outcomes"]) for r in report["rows"]] == [20, 20]
    md = (tmp_path / "ablation.md").read_text()
    # Wilson 95 %: 3/20 -> 5.2-36.0 %, 9/20 -> 25.8-65.8 %
    assert "| R | 15 % | 5–36 % | 4.90 | 20 | — | — |" in md
    assert "| + G | 45 % | 26–66 % | 6.70 | 20 | 0.07 (7/1) | 0.07 (7/1) |" in md


def test_the_side_row_is_tested_against_r_not_the_row_above(tmp_path, monkeypatch):
    # R solves seeds 0-2, + G seeds 0-9 (7 more), the side row seeds 0-3 (1 more than R, 6 fewer than + G)
    wins = {"r": [i < 3 for i in range(20)], "g": [i < 10 for i in range(20)],
            "r_hb_stage_1": [i < 4 for i in range(20)]}

    monkeypatch.setattr(ablation, "run_pipeline", _pipeline_that_solves(wins))
    run_ablation(get_pipeline_config("test"), "open_box", tmp_path / "data", tmp_path,
                 rows=["R", "+ G", "R + HB stage 1"], log=lambda _: None)
    md = (tmp_path / "ablation.md").read_text()
    # against R: 1 seed only the side row solved, none only R -> McNemar p = 1.0 (not + G's 6/0, p = 0.03)
    assert "| R + HB stage 1 | 20 % | 8–42 % | 5.20 | 20 | 1.00 (1/0) | 1.00 (1/0) |" in md
    assert "side row, tested against R" in md
