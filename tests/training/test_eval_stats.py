"""Confidence intervals and exact tests of evaluations, against hand-computed values, and the compare command."""

from __future__ import annotations

import json

import pytest

from training.eval import compare
from training.eval.stats import fisher_exact, mcnemar_exact, paired, wilson_interval


def test_wilson_interval_hand_computed():
    # 9/20, z = 1.96: centre (0.45 + 0.09604) / 1.19208 = 0.45806, half 1.96 * sqrt(0.012375 + 0.002401) / 1.19208
    lo, hi = wilson_interval(9, 20)
    assert lo == pytest.approx(0.2582, abs=2e-4) and hi == pytest.approx(0.6579, abs=2e-4)
    lo, hi = wilson_interval(0, 10)  # 0/10: [0, z^2 / (n + z^2)] = [0, 3.8415 / 13.8415]
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_fisher_exact_hand_computed():
    # 3/3 vs 0/3: of C(6, 3) = 20 equally likely tables only (3, 0) and (0, 3) are this extreme -> 2 / 20
    assert fisher_exact(3, 3, 0, 3) == pytest.approx(0.1)
    assert fisher_exact(1, 2, 1, 2) == pytest.approx(1.0)
    # 2/4 vs 0/4: pmf of x = 0, 1, 2 successes in A with 2 in total: 6/28, 16/28, 6/28 -> p = 12/28
    assert fisher_exact(2, 4, 0, 4) == pytest.approx(12 / 28)


def test_mcnemar_exact_hand_computed():
    assert mcnemar_exact(5, 0) == pytest.approx(2 / 32)  # both tails of Binomial(5, 1/2)
    assert mcnemar_exact(7, 1) == pytest.approx(2 * 9 / 256)
    assert mcnemar_exact(2, 2) == pytest.approx(1.0) and mcnemar_exact(0, 0) == 1.0


def test_bad_counts_name_the_field():
    with pytest.raises(ValueError, match="rate_successes"):
        wilson_interval(5, 3)
    with pytest.raises(ValueError, match="b_episodes"):
        fisher_exact(1, 2, 0, -1)
    with pytest.raises(ValueError, match="a_only"):
        mcnemar_exact(1.5, 0)


def test_paired_uses_only_the_common_seeds():
    a = [{"seed": s, "success": s < 2, "score": 10 if s < 2 else 4} for s in range(4)]
    b = [{"seed": s, "success": s >= 1, "score": 10 if s >= 1 else 7} for s in range(1, 6)]  # seeds 1..5
    r = paired(a, b)  # common seeds 1, 2, 3: A solves 1; B solves 1, 2, 3
    assert (r["seeds_n"], r["a_successes"], r["b_successes"], r["a_only"], r["b_only"]) == (3, 1, 3, 0, 2)
    assert r["mcnemar_p"] == pytest.approx(0.5) and r["score_diff_b_minus_a"] == pytest.approx(4.0)


def _report(path, task, successes, settings):
    episodes = [{"seed": 100000 + i, "success": ok, "score": 10 if ok else 4, "steps": 900, "subtasks": {},
                 "wall_s": 1.0} for i, ok in enumerate(successes)]
    path.mkdir()
    (path / "eval.json").write_text(json.dumps({"evaluator": "lockstep", "task": task, "objects": "seen",
                                                "policy_id": "p", "settings": settings, "checkpoint": None,
                                                "episodes": episodes}))
    return path


def test_compare_command_prints_the_test_and_a_json_line(tmp_path, capsys):
    a = _report(tmp_path / "a", "open_box", [True] * 2 + [False] * 8, {"cadence": "asap"})
    b = _report(tmp_path / "b", "open_box", [True] * 7 + [False] * 3, {"cadence": "every_k"})
    assert compare.main([str(a), str(b / "eval.json")]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    r = json.loads(out[-1])
    assert (r["a_only"], r["b_only"], r["mcnemar_p"]) == (0, 5, 0.0625)
    # 2/10 vs 7/10 unpaired: Fisher's exact p = 0.0698 (hypergeometric, 9 successes in 20)
    assert r["fisher_p_all_episodes"] == pytest.approx(0.0698, abs=1e-4)
    assert r["settings_differ"] == {"cadence": ["asap", "every_k"]} and "McNemar exact p = 0.062" in out[-2]
    other = _report(tmp_path / "c", "pick_place", [True] * 10, {"cadence": "asap"})
    assert compare.main([str(a), str(other)]) == 2
    assert "task:" in capsys.readouterr().err
