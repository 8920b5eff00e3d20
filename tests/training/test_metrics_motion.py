"""Motion profiles v_t (Appendix A, action-based pairing): per-group RMS change, 9-frame smoothing, 90th-percentile
normalisation, cap 3."""

import numpy as np
import pytest

from training.metrics import motion_profile, progress
from training.metrics.motion import group_rms_change


def actions_from_deltas(deltas: np.ndarray) -> np.ndarray:
    """(T-1, 24) per-step changes -> (T, 24) actions starting at 0."""
    return np.concatenate([np.zeros((1, 24)), np.cumsum(deltas, axis=0)])


def test_constant_speed_of_one_group_is_level_one_there_and_zero_elsewhere():
    d = np.zeros((29, 24))
    d[:, 0:6] = 0.1  # left arm: 0.1 rad per step on every joint -> RMS 0.1
    v = motion_profile(actions_from_deltas(d))
    assert v.shape == (29, 4)
    np.testing.assert_allclose(group_rms_change(actions_from_deltas(d))[:, 0], 0.1)
    np.testing.assert_allclose(v[:, 0], 1.0)
    np.testing.assert_array_equal(v[:, 1:], 0.0)


def test_rms_is_taken_within_each_group():
    d = np.zeros((1, 24))
    d[0, 18:24] = [0.3, 0.4, 0.0, 0.0, 0.0, 0.0]  # right hand
    np.testing.assert_allclose(group_rms_change(actions_from_deltas(d))[0], [0, 0, 0, np.sqrt(0.25 / 6)])


def test_nine_frame_smoothing_then_percentile_normalisation():
    # right hand: 0.01 per step, one step of 1.0 at row 10. The centred 9-frame mean spreads it over rows 6..14:
    # (8 * 0.01 + 1) / 9 = 0.12 there, 0.01 elsewhere (20 rows). The 90th percentile of 29 rows (position 25.2 in
    # sorted order) is 0.12, so the burst reads 1 and the rest 0.01 / 0.12.
    d = np.zeros((29, 24))
    d[:, 18:24] = 0.01
    d[10, 18:24] = 1.0
    v = motion_profile(actions_from_deltas(d))[:, 3]
    np.testing.assert_allclose(v[6:15], 1.0)
    np.testing.assert_allclose(np.delete(v, range(6, 15)), 0.01 / 0.12)


def test_isolated_extreme_change_is_capped_at_three():
    d = np.zeros((29, 24))
    d[:, 6:12] = 0.01
    d[10, 6:12] = 1.0  # without smoothing: 100 x the 90th percentile
    v = motion_profile(actions_from_deltas(d), smooth=1)[:, 1]
    assert v[10] == 3.0
    np.testing.assert_allclose(np.delete(v, 10), 1.0)


def test_a_channel_still_90_percent_of_the_time_maps_motion_to_the_cap():
    d = np.zeros((29, 24))
    d[3, 0:6] = 0.5
    v = motion_profile(actions_from_deltas(d), smooth=1)[:, 0]
    assert v[3] == 3.0 and np.delete(v, 3).max() == 0.0


def test_progress_runs_from_zero_to_one():
    np.testing.assert_allclose(progress([0, 5, 10], 11), [0.0, 0.5, 1.0])


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="actions: need at least 2 steps"):
        motion_profile(np.zeros((1, 24)))
    with pytest.raises(ValueError, match="actions: expected 24 coordinates"):
        motion_profile(np.zeros((5, 12)))
