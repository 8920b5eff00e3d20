"""The curation report's numbers add up (per recording and over many), it renders as Markdown, and a bad
configuration value is refused with its field named."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.training.test_curation_helpers import clean_recording
from training.data.curation import CurationConfig, CurationError, CurationReport, curate
from training.data.curation_report import FILTERS
from training.data.defects import DefectRates, inject_defects, inject_out_of_view, inject_walking


def _defective(seed: int, duration_s: float = 90.0):
    return inject_defects(clean_recording(duration_s, seed=seed), np.random.default_rng(seed))


def test_every_timeline_frame_is_counted_once():
    for seed in range(3):
        rep = curate(_defective(seed)).report
        assert sum(rep.removed.values()) + rep.kept_frames == rep.timeline_frames
        assert list(rep.removed) == list(FILTERS)
        assert all(0 <= rep.injected_removed[k] <= rep.injected[k] for k in rep.injected)


def test_reports_of_many_recordings_add_up():
    results = [curate(_defective(seed)) for seed in range(3)]
    total = CurationReport.total([r.report for r in results])
    assert total.recordings == 3
    assert total.timeline_frames == sum(len(r.t) for r in results)
    assert total.segments == sum(len(r.segments) for r in results)
    for name in FILTERS:
        assert total.removed[name] == sum(int(np.sum(r.removed_by == name)) for r in results)
    assert total.kept_frames == sum(sum(len(s.t) for s in r.segments) for r in results)
    assert total.removed_s("locomotion") == pytest.approx(total.removed["locomotion"] / 30.0)


def test_the_report_compares_what_was_removed_with_what_was_injected():
    rec = inject_out_of_view(clean_recording(40.0), np.random.default_rng(0), 15.0, 6.0)
    rec = inject_walking(rec, np.random.default_rng(1), 30.0, 1.0, 1.0)  # 2 s walk, with margins 29..33 s
    rep = curate(rec).report
    assert rep.injected == rep.injected_removed == {"out_of_view": 181, "walking": 121}
    assert rep.removed["hands_visible"] == 181 and rep.removed["locomotion"] == 121 and rep.clean_removed == 0
    md = rep.to_markdown()
    assert "| locomotion | locomotion >= 1 s and >= 1 m, +-1 s | 121 | 4.03 |" in md
    assert "| walking | 4.03 | 4.03 | 0.00 |" in md and "| total | | 1201 | 40.03 | 100.0 % |" in md


def test_reports_with_different_configs_do_not_add():
    rec = clean_recording(10.0)
    with pytest.raises(ValueError, match="different curation configs"):
        curate(rec).report + curate(rec, CurationConfig(min_episode_s=3.0)).report


@pytest.mark.parametrize("field, value", [
    ("max_pose_error_s", -0.02), ("min_visible_ratio", 1.5), ("timeline_hz", 0.0), ("vertical_axis", 3),
    ("locomotion_margin_s", float("nan")), ("min_clip_s", "5"), ("min_valid_ratio", True),
])
def test_a_bad_config_value_names_the_field(field, value):
    with pytest.raises(CurationError, match=f"CurationConfig.{field}"):
        CurationConfig(**{field: value})


def test_config_json_round_trip_and_unknown_field():
    c = CurationConfig(min_clip_s=4.0)
    assert CurationConfig.from_json(c.to_json()) == c
    with pytest.raises(CurationError, match="CurationConfig.min_clip: unknown field"):
        CurationConfig.from_json(json.dumps({"min_clip": 4.0}))
    with pytest.raises(CurationError, match="config: expected a CurationConfig"):
        curate(clean_recording(5.0), {"min_clip_s": 4.0})


@pytest.mark.parametrize("field, value", [("walks_per_min", -1.0), ("gap_s", (0.5, 0.1)), ("walk_hidden_p", 2.0)])
def test_bad_defect_rates_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"DefectRates.{field}"):
        DefectRates(**{field: value})


def test_report_dict_round_trip_is_plain_json():
    rep = curate(_defective(0, 30.0)).report
    raw = json.loads(json.dumps(rep.to_dict()))
    assert CurationReport.from_dict(raw) == rep


def test_curation_imports_no_training_framework_or_transport():
    code = ("import sys, training.data.curation, training.data.defects; "
            "print(sorted(m for m in ('torch', 'zenoh', 'fastapi', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip() == "[]"
