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
