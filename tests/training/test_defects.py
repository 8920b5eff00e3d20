"""The defect injectors: what each one changes, the ground truth it records, and the seeded mix."""

import json

import numpy as np
import pytest

from shared.action_layout import SIDES
from tests.training.test_curation_helpers import clean_recording
from training.data.curation import curate
from training.data.curation_filters import laplacian_sharpness
from training.data.defects import (DefectRates, inject_blur, inject_clock_jump, inject_defects, inject_dropout,
                                   inject_jitter, inject_stream_gap, inject_walking)
from training.data.recording import HumanRecording

RNG = np.random.default_rng


def test_injectors_leave_the_input_alone_and_record_json_ground_truth(tmp_path):
    clean = clean_recording(30.0)
    before = (clean.pose_t.copy(), clean.tracked["left"].copy(), clean.head_pos.copy())
    rec = inject_walking(inject_dropout(clean, RNG(0), 5.0, 1.0), RNG(1), 12.0, 1.2, 1.0, hide_hands=True)
    np.testing.assert_array_equal(clean.pose_t, before[0])
    np.testing.assert_array_equal(clean.tracked["left"], before[1])
    np.testing.assert_array_equal(clean.head_pos, before[2])
    assert "defects" not in clean.meta
    kinds = [d["kind"] for d in rec.meta["defects"]]
    assert kinds == ["dropout", "walking"]
    json.dumps(rec.meta)  # plain JSON: it is saved with the recording
    back = HumanRecording.load(rec.save(tmp_path / "rec"))
    assert back.meta["defects"] == rec.meta["defects"]


def test_blur_blurs_the_frames_and_drops_the_sharpness():
    rec = clean_recording(10.0, frames_hw=(24, 32))
    out = inject_blur(rec, RNG(0), 4.0, 1.0, sigma=2.5)
    sel = (rec.video_t >= 4.0) & (rec.video_t <= 5.0)
    np.testing.assert_array_equal(out.frames["ego"][~sel], rec.frames["ego"][~sel])
    i = int(np.flatnonzero(sel)[0])
    assert laplacian_sharpness(out.frames["ego"][i]) < 0.2 * laplacian_sharpness(rec.frames["ego"][i])
    assert np.all(out.sharpness[sel] < 0.2 * rec.sharpness[sel]) and np.all(out.sharpness[~sel] == 100.0)
    assert out.meta["defects"][0]["mean_drop"] < 0.2
    res = curate(out)
    assert set(res.removed_by[(res.t >= 4.0) & (res.t <= 5.0)]) == {"blur"}


def test_blur_without_frames_scales_the_sharpness():
    out = inject_blur(clean_recording(10.0), RNG(0), 4.0, 1.0, factor=0.1)
    assert np.sum(np.isclose(out.sharpness, 10.0)) == 31  # 4.0 .. 5.0 s at 30 Hz


def test_walking_moves_head_and_wrists_out_and_back_horizontally():
    rec = clean_recording(20.0)
    out = inject_walking(rec, RNG(0), 5.0, 2.0, 1.0)
    d = out.meta["defects"][0]
    assert d["span"] == pytest.approx([5.0, 9.0]) and d["ruined"][0] == pytest.approx([4.0, 10.0])
    shift = out.head_pos - rec.head_pos
    assert np.max(np.linalg.norm(shift[:, :2], axis=1)) == pytest.approx(2.0)
    assert np.abs(shift[:, 2]).max() <= 0.02 + 1e-12  # only a step bob vertically
    np.testing.assert_allclose(shift[out.video_t > 9.0], 0.0, atol=1e-12)  # back where it started
    wrist_shift = out.wrist_pos["left"] - rec.wrist_pos["left"]
    assert np.max(np.linalg.norm(wrist_shift[:, :2], axis=1)) == pytest.approx(2.0)  # the hands walk along
    assert out.hands_visible.all()


def test_timestamp_faults_change_the_clocks_as_stated():
    rec = clean_recording(20.0)
    jit = inject_jitter(rec, RNG(0), 0.002)
    assert 0 < np.abs(jit.pose_t - rec.pose_t).max() <= 0.004 + 1e-9 and np.all(np.diff(jit.pose_t) > 0)
    assert [(d["kind"], d["ruined"]) for d in jit.meta["defects"]] == [("pose_jitter", []), ("video_jitter", [])]
    assert 0 < np.abs(jit.video_t - rec.video_t).max() <= 0.004 + 1e-9
    assert not (curate(jit).removed_by != "").any()
    jump = inject_clock_jump(rec, RNG(0), "pose", 10.0, 0.05)
    late = rec.pose_t >= 10.0
    assert len(jump.pose_t) == len(rec.pose_t) - 5  # the samples of the last 50 ms are stamped past the end
    np.testing.assert_allclose(jump.pose_t[late[:-5]] - rec.pose_t[late][:-5], 0.05)
    assert jump.pose_t[-1] <= rec.pose_t[-1]
    gap = inject_stream_gap(clean_recording(20.0, frames_hw=(8, 8)), RNG(0), "video", 10.0, 0.5)
    assert len(gap.video_t) == len(rec.video_t) - 14 and len(gap.frames["ego"]) == len(gap.video_t)
    with pytest.raises(ValueError, match="stream: expected 'pose' or 'video'"):
        inject_stream_gap(rec, RNG(0), "audio", 10.0, 0.5)


def test_dropout_flags_the_chosen_hand_only():
    out = inject_dropout(clean_recording(10.0), RNG(0), 3.0, 0.5, ("right",))
    assert out.tracked["left"].all() and (~out.tracked["right"]).sum() == 46  # 3.0 .. 3.5 s at 90 Hz


def test_the_mix_is_seeded_and_the_filters_remove_all_it_ruins():
    clean = clean_recording(120.0)
    a = inject_defects(clean, RNG(7))
    b = inject_defects(clean, RNG(7))
    assert a.meta["defects"] == b.meta["defects"]
    np.testing.assert_array_equal(a.pose_t, b.pose_t)
    none = inject_defects(clean, RNG(7), DefectRates.none())
    np.testing.assert_array_equal(none.pose_t, clean.pose_t)
    assert none.meta["defects"] == []
    kinds = set()
    for seed in range(6):
        rep = curate(inject_defects(clean_recording(120.0, seed=seed), RNG(seed))).report
        kinds |= set(rep.injected)
        for kind, n in rep.injected.items():
            if kind != "out_of_view":  # the paper's 90 % rule keeps short hidden spans inside long clips
                assert rep.injected_removed[kind] == n, kind
    assert {"walking", "blur", "dropout", "out_of_view"} <= kinds
    assert kinds & {"pose_gap", "video_gap", "pose_clock_jump", "video_clock_jump"}


@pytest.mark.parametrize("side", SIDES)
def test_each_side_dropout_is_caught(side):
    out = inject_dropout(clean_recording(20.0), RNG(0), 8.0, 1.0, (side,))
    res = curate(out)
    assert res.report.injected_removed["dropout"] == res.report.injected["dropout"] > 0


def test_rates_come_from_plain_values_too():
    clean = clean_recording(60.0)
    a = inject_defects(clean, RNG(3), {"walks_per_min": 2.0, "walk_m": [1.0, 1.5]})
    b = inject_defects(clean, RNG(3), DefectRates(walks_per_min=2.0, walk_m=(1.0, 1.5)))
    assert a.meta["defects"] == b.meta["defects"]
    with pytest.raises(ValueError, match="DefectRates.walks: unknown field"):
        inject_defects(clean, RNG(3), {"walks": 2.0})


def test_blur_of_an_unmeasured_recording_ruins_nothing():
    rec = clean_recording(10.0)
    rec.sharpness[:] = 0.0  # rendered off: no sharpness score
    out = inject_blur(rec, RNG(0), 4.0, 1.0)
    assert out.meta["defects"][0]["ruined"] == [] and not (curate(out).removed_by != "").any()
