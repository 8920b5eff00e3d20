"""The pipeline's command line: its arguments are checked before anything runs."""

import pytest

from training.pipeline.__main__ import parse


def test_threads_must_be_positive(capsys):
    with pytest.raises(SystemExit):
        parse(["--threads", "0"])
    assert "--threads: must be >= 1, got 0" in capsys.readouterr().err


def test_defaults_and_threads():
    a = parse(["--threads", "1", "--steps", "stage1,stage2"])
    assert a.threads == 1 and a.steps == ["stage1", "stage2"] and a.out == "runs/pipeline_open_box"
    assert parse([]).threads is None


def test_an_unknown_config_is_named(capsys):
    with pytest.raises(SystemExit):
        parse(["--config", "nope"])
    assert "nope" in capsys.readouterr().err


def test_train_seed_reaches_every_stage_config(monkeypatch, tmp_path, capsys):
    from training.pipeline import run

    a = parse(["--train-seed", "2", "--config", "test"])
    assert a.cfg.train_seed == 2 and parse([]).cfg.train_seed == 0
    seen = []
    monkeypatch.setattr(run, "train_stage", lambda tc, data, out, **kw: seen.append((tc.name, tc.seed)) or {})
    (tmp_path / "R").mkdir()
    run._stage("stage2", a.cfg, [tmp_path / "R"], tmp_path, None, "cpu", None, False, mix={"R": 1.0})
    run._stage("stage3", parse(["--config", "test"]).cfg, [tmp_path / "R"], tmp_path, None, "cpu", None, False)
    assert seen == [("test-tiny-stage2", 2), ("test-tiny-stage3", 0)]
    with pytest.raises(SystemExit):
        parse(["--train-seed", "-1"])
    assert "train_seed: must be an integer >= 0" in capsys.readouterr().err


def test_dagger_episodes_sets_the_run_budget_and_is_refused_by_the_ablation(capsys):
    assert parse(["--dagger-episodes", "24"]).cfg.dagger_episodes == 24
    assert parse([]).cfg.dagger_episodes == 8  # the cpu config's
    with pytest.raises(SystemExit):
        parse(["ablation", "--dagger-episodes", "24"])
    assert "--dagger-episodes: run only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse(["--dagger-episodes", "-1"])
    assert "dagger_episodes and eval_episodes must be >= 0" in capsys.readouterr().err
