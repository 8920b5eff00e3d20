"""Per-seed difficulty: pooled outcomes over reports, the seeds' layouts from the real scene, their correlation."""

import json
import math

import pytest

from services.robot_sim.tasks.open_box import BOX_RANGE, PAD_RANGE, TOY_RANGE
from training.eval.difficulty import layout_correlation, main, pooled_outcomes, seed_layouts


def _report(scores: dict[int, int], policy_id="p", task="open_box", objects="seen"):
    return {"task": task, "objects": objects, "policy_id": policy_id, "evaluator": "lockstep", "settings": {},
            "checkpoint": None,
            "episodes": [{"seed": s, "score": v, "success": v == 10} for s, v in scores.items()]}


def test_pooled_outcomes_count_every_report_but_the_experts():
    reports = [_report({1: 10, 2: 4}), _report({1: 7, 2: 10, 3: 0}), _report({1: 10, 2: 10}, "scripted_expert")]
    out = pooled_outcomes(reports)
    assert out[1] == {"runs": 2, "solved": 1, "scores": [10, 7], "rate": 0.5}
    assert out[2]["solved"] == 1 and out[3] == {"runs": 1, "solved": 0, "scores": [0], "rate": 0.0}
    assert pooled_outcomes(reports, include_expert=True)[1]["runs"] == 3
    with pytest.raises(ValueError, match="one task and object set"):
        pooled_outcomes([_report({1: 10}), _report({1: 10}, task="pick_place")])


def test_layout_correlation_by_hand():
    layouts = {s: {"x": float(s), "c": 1.0} for s in range(4)}
    outcomes = {s: {"rate": r} for s, r in zip(range(4), [0.0, 0.0, 1.0, 1.0])}
    corr = layout_correlation(layouts, outcomes)
    assert corr["x"] == pytest.approx(2 / math.sqrt(5), abs=1e-3)  # cov 2/4, sd_x sqrt(5/4), sd_rate 1/2
    assert math.isnan(corr["c"])
    with pytest.raises(ValueError, match=">= 3 seeds"):
        layout_correlation({0: {"x": 0.0}}, {0: {"rate": 1.0}})


def test_seed_layouts_are_the_seeded_scene():
    lay = seed_layouts("open_box", [5, 6, 5])
    assert lay[5] != lay[6]
    assert seed_layouts("open_box", [5]) == {5: lay[5]}
    for v in lay.values():
        assert BOX_RANGE["x"][0] <= v["box_x"] <= BOX_RANGE["x"][1]
        assert PAD_RANGE["y"][0] <= v["pad_y"] <= PAD_RANGE["y"][1]
        assert abs(v["toy_dx"]) <= TOY_RANGE["dx"][1] + 0.003  # the toy settles on the floor by a few mm at most
    pick = seed_layouts("pick_place", [1])[1]
    assert set(pick) == {"block_x", "block_y", "block_yaw", "pad_x", "pad_y"}


def test_cli_writes_the_table_and_ends_with_json(tmp_path, capsys):
    paths = []
    for i, scores in enumerate([{1: 10, 2: 4, 3: 7}, {1: 10, 2: 0, 3: 10}]):
        p = tmp_path / f"e{i}" / "eval.json"
        p.parent.mkdir()
        p.write_text(json.dumps(_report(scores)))
        paths.append(str(p.parent))
    assert main(paths + ["--out", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    last = json.loads(out[-1])
    assert last["seeds"] == 3 and last["reports"] == 2 and "box_x" in last["correlation"]
    md = (tmp_path / "d" / "difficulty.md").read_text()
    assert md.index("| 2 | 0 / 2 |") < md.index("| 3 | 1 / 2 |") < md.index("| 1 | 2 / 2 |")  # hardest first
    saved = json.loads((tmp_path / "d" / "difficulty.json").read_text())
    assert saved["seeds"]["1"]["rate"] == 1.0 and "box_x" in saved["seeds"]["1"]["layout"]
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main([str(bad)]) == 2
    assert "not a readable eval report" in capsys.readouterr().err
