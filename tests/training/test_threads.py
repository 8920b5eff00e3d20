"""The shared --threads option: an integer >= 1, or argparse's usage error naming the flag."""

import argparse

import pytest
import torch

from training.threads import set_torch_threads, thread_count


def test_counts_below_one_and_words_are_usage_errors(capsys):
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=thread_count)
    assert p.parse_args(["--threads", "3"]).threads == 3
    for bad, said in (("0", "must be >= 1, got 0"), ("-2", "must be >= 1, got -2"), ("1.5", "must be an integer >= 1, got '1.5'")):
        with pytest.raises(SystemExit):
            p.parse_args([f"--threads={bad}"])
        assert f"argument --threads: {said}" in capsys.readouterr().err


def test_the_setter_sets_and_none_keeps_torchs_count():
    before = torch.get_num_threads()
    try:
        set_torch_threads(1)
        assert torch.get_num_threads() == 1
        set_torch_threads(None)
        assert torch.get_num_threads() == 1
        with pytest.raises(argparse.ArgumentTypeError):
            set_torch_threads(0)
    finally:
        torch.set_num_threads(before)
