"""Each curation filter removes exactly the defect injected into a crafted recording, nothing else."""

import numpy as np
import pytest

from tests.training.test_curation_helpers import check_exact, clean_recording, replace
from training.data.curation import CurationConfig, curate
from training.data.curation_filters import runs, visible_clips
from training.data.defects import (inject_blur, inject_clock_jump, inject_dropout, inject_out_of_view,
                                   inject_stream_gap, inject_walking)

RNG = np.random.default_rng


def test_clean_recording_is_kept_whole_as_one_episode():
    rec = clean_recording(40.0)
    res = curate(rec)
    assert len(res.segments) == 1 and res.valid_ratio == 1.0
    seg = res.segments[0]
    assert seg.duration_s == pytest.approx(40.0) and len(seg.t) == 1201
    np.testing.assert_array_equal(seg.video_idx, np.arange(1201))  # video at 30 Hz: the timeline's own frames
    np.testing.assert_array_equal(seg.pose_idx, 3 * np.arange(1201))  # pose at 90 Hz: every third sample
    assert sum(res.report.removed.values()) == 0 and res.report.kept_frames == 1201


@pytest.mark.parametrize("inject, expected", [
    (lambda r: inject_out_of_view(r, RNG(0), 15.0, 6.0), "hands_visible"),
    (lambda r: inject_walking(r, RNG(1), 15.0, 1.5, 1.0), "locomotion"),
    (lambda r: inject_blur(r, RNG(2), 18.0, 1.0), "blur"),
    (lambda r: inject_dropout(r, RNG(3), 12.0, 0.7, ("left",)), "untracked"),
    (lambda r: inject_stream_gap(r, RNG(4), "pose", 20.0, 0.2), "pose_timestamp"),
    (lambda r: inject_stream_gap(r, RNG(5), "video", 20.0, 0.2), "video_timestamp"),
    (lambda r: inject_clock_jump(r, RNG(6), "pose", 25.0, 0.06), "pose_timestamp"),
    (lambda r: inject_clock_jump(r, RNG(7), "video", 25.0, 0.08), "video_timestamp"),
], ids=["out_of_view", "walking", "blur", "dropout", "pose_gap", "video_gap", "pose_jump", "video_jump"])
def test_each_filter_removes_exactly_its_defect(inject, expected):
    res = check_exact(inject(clean_recording(40.0)), expected)
    assert len(res.segments) >= 2  # split at the defect


def test_walking_is_removed_with_its_one_second_margins():
    rec = inject_walking(clean_recording(40.0), RNG(0), 15.0, 1.5, 1.0)  # 1.5 m out and back at 1 m/s: 3 s
    res = check_exact(rec, "locomotion")
    gone = res.t[res.removed_by != ""]
    assert gone[0] == pytest.approx(14.0) and gone[-1] == pytest.approx(19.0)


def test_a_walk_with_the_hands_out_of_view_goes_first_to_the_visibility_filter():
    rec = inject_walking(clean_recording(40.0), RNG(0), 15.0, 3.0, 1.0, hide_hands=True)  # 6 s: 85 % visible
    res = curate(rec)
    walk, margins = (res.t >= 15.0 - 1e-9) & (res.t <= 21.0 + 1e-9), (res.t >= 14.0 - 1e-9) & (res.t <= 22.0 + 1e-9)
    assert set(res.removed_by[walk]) == {"hands_visible"}
    assert set(res.removed_by[margins & ~walk]) == {"locomotion"}
    assert set(res.removed_by[~margins]) == {""}


@pytest.mark.parametrize("distance, speed, removed", [
    (1.0, 2.0, True),  # exactly 1.0 s (out 0.5 s, back 0.5 s) and exactly 1.0 m
    (0.99, 1.98, False),  # 1.0 s but 0.99 m
    (1.0, 1.0 / (14 / 30), False),  # 1.0 m but 28 frames = 0.933 s
])
def test_locomotion_thresholds_are_inclusive(distance, speed, removed):
    rec = inject_walking(clean_recording(30.0), RNG(0), 12.0, distance, speed)
    walk = rec.meta["defects"][-1]
    res = curate(rec)
    if removed:
        assert walk["span"][1] - walk["span"][0] == pytest.approx(1.0)
        check_exact(rec, "locomotion")
    else:
        assert walk["ruined"] == [] and not (res.removed_by != "").any()


@pytest.mark.parametrize("error_ms, invalid", [(20.0, False), (21.0, True)])
def test_pose_timestamp_tolerance_is_20_ms(error_ms, invalid):
    rec = clean_recording(20.0)
    keep = np.abs(rec.pose_t - 10.0) > 0.03  # drop the samples around t = 10 s, put two back at +-error
    pt = np.sort(np.concatenate([rec.pose_t[keep], [10.0 - error_ms / 1000, 10.0 + error_ms / 1000]]))
    n = len(pt)
    per_side = {k: {s: np.resize(v[s][:1], (n,) + v[s].shape[1:]) for s in v}
                for k, v in (("wrist_pos", rec.wrist_pos), ("wrist_quat", rec.wrist_quat),
                             ("tracked", rec.tracked), ("fingers", rec.fingers))}
    res = curate(replace(rec, pose_t=pt, **per_side))
    gone = res.t[res.removed_by != ""]
    if invalid:
        assert list(res.removed_by[res.removed_by != ""]) == ["pose_timestamp"] and gone[0] == pytest.approx(10.0)
    else:
        assert len(gone) == 0


@pytest.mark.parametrize("error_ms, invalid", [(25.0, False), (26.0, True)])
def test_video_timestamp_tolerance_is_25_ms(error_ms, invalid):
    rec = clean_recording(20.0)
    vt = rec.video_t.copy()
    i = 300  # the frame at t = 10 s goes; its neighbours move to 10 s +- error
    vt[i - 1], vt[i + 1] = 10.0 - error_ms / 1000, 10.0 + error_ms / 1000
    keep = np.arange(len(vt)) != i
    rec = replace(rec, video_t=vt[keep], hands_visible=rec.hands_visible[keep], head_pos=rec.head_pos[keep],
                  head_quat=rec.head_quat[keep], sharpness=rec.sharpness[keep])
    res = curate(rec)
    gone = res.removed_by != ""
    if invalid:
        assert list(res.removed_by[gone]) == ["video_timestamp"] and res.t[gone][0] == pytest.approx(10.0)
    else:
        assert not gone.any()


def test_a_short_hidden_span_inside_a_long_clip_is_kept_by_the_90_percent_rule():
    rec = inject_out_of_view(clean_recording(30.0), RNG(0), 14.0, 0.5)
    res = curate(rec)
    assert not (res.removed_by != "").any() and len(res.segments) == 1


@pytest.mark.parametrize("hidden, removed", [(60, 0), (61, 61)])
def test_visible_ratio_threshold_is_90_percent(hidden, removed):
    rec = clean_recording(20.0)  # 601 frames: a clip of all of them holds 90 % with up to 60 hidden
    vis = rec.hands_visible.copy()
    vis[270:270 + hidden] = False
    res = curate(replace(rec, hands_visible=vis))
    assert res.report.removed["hands_visible"] == removed and sum(res.report.removed.values()) == removed


@pytest.mark.parametrize("frames, kept", [(151, True), (150, False)])
def test_a_clip_needs_5_s(frames, kept):
    rec = clean_recording(20.0)
    vis = np.zeros(len(rec.video_t), bool)
    vis[300:300 + frames] = True  # 151 frames from t = 10 s: exactly 5.0 s
    res = curate(replace(rec, hands_visible=vis), CurationConfig(min_valid_ratio=0.0))
    assert [s.duration_s for s in res.segments] == ([pytest.approx(5.0)] if kept else [])


@pytest.mark.parametrize("gap_frames, kept", [(61, True), (60, False)])
def test_episodes_need_2_s(gap_frames, kept):
    rec = clean_recording(30.0)
    tracked = {s: v.copy() for s, v in rec.tracked.items()}
    a = 300  # untracked single pose samples at timeline frames 300 and 300 + gap_frames + 1
    for k in (a, a + gap_frames + 1):
        tracked["left"][3 * k] = False
    res = curate(replace(rec, tracked=tracked))
    assert res.report.removed["untracked"] == 2
    assert res.report.removed["min_episode"] == (0 if kept else gap_frames)
    assert len(res.segments) == (3 if kept else 2)


@pytest.mark.parametrize("hidden, rejected", [(600, False), (601, True)])
def test_valid_ratio_below_one_half_discards_the_recording(hidden, rejected):
    rec = clean_recording(39.0 + 29 / 30)  # 1200 frames
    vis = rec.hands_visible.copy()
    vis[len(vis) - hidden:] = False
    res = curate(replace(rec, hands_visible=vis))
    assert res.valid_ratio == pytest.approx((1200 - hidden) / 1200)
    assert res.report.rejected == int(rejected) and (len(res.segments) == 0) == rejected
    assert res.report.removed["valid_ratio"] == (1200 - hidden if rejected else 0)


def test_visible_clips_hold_the_ratio_and_length_on_random_patterns():
    rng = RNG(11)
    t = np.arange(900) / 30.0
    for _ in range(30):
        vis = np.repeat(rng.random(90) < rng.uniform(0.6, 1.0), 10)  # 1/3-s blocks
        keep = visible_clips(t, vis, 5.0, 0.9)
        for a, b in runs(keep):  # adjacent clips join a run; each run still holds both rules
            assert vis[a] and vis[b - 1] and t[b - 1] - t[a] >= 5.0 - 1e-9 and vis[a:b].mean() >= 0.9 - 1e-12
        for a, b in runs(vis):  # a visible stretch of >= 5 s is always kept whole
            if t[b - 1] - t[a] >= 5.0:
                assert keep[a:b].all()
