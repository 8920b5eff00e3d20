"""H_hand, paper eq. (8), Appendix A: finger signals -> 6 normalised Revo2 commands, calibrated per channel and
clipped to [0, 1] (hand-computed values)."""

from __future__ import annotations

import numpy as np
import pytest

from services.teleop.hand import HandCalibration, hand_retarget


def test_eq8_glove_signals_map_one_to_one():
    b = [0.0, 0.25, 0.5, 0.75, 1.0, 0.1]
    np.testing.assert_array_equal(hand_retarget(b, HandCalibration.glove()), b)


def test_eq8_per_channel_calibration_by_hand_and_clipped():
    """open 0.2 / closed 0.8 on every channel: m = (b - 0.2) / 0.6."""
    cal = HandCalibration(tuple((c,) for c in range(6)), (0.2,) * 6, (0.8,) * 6)
    m = hand_retarget([0.2, 0.5, 0.8, 0.35, 0.9, 0.0], cal)
    np.testing.assert_allclose(m, [0.0, 0.5, 1.0, 0.25, 1.0, 0.0], atol=1e-15)  # 0.9 and 0.0 clipped


def test_eq8_inverted_sensor_and_averaged_sources():
    """A sensor that reads high when open (open 0.9, closed 0.1) and a channel averaging signals 2 and 3."""
    cal = HandCalibration(((0,), (1,), (2, 3), (4,), (5,), (6,)), (0.9, 0, 0, 0, 0, 0), (0.1, 1, 1, 1, 1, 1))
    m = hand_retarget([0.7, 0.3, 0.2, 0.6, 0.0, 0.0, 1.0], cal)
    # (0.7 - 0.9) / (0.1 - 0.9) = 0.25; (0.2 + 0.6) / 2 = 0.4
    np.testing.assert_allclose(m, [0.25, 0.3, 0.4, 0.0, 0.0, 1.0], atol=1e-15)


def test_eq8_controller_preset_trigger_and_grip():
    m = hand_retarget([0.6, 0.2], HandCalibration.controller())  # trigger 0.6, grip 0.2
    np.testing.assert_allclose(m, [0.2, 0.6, 0.6, 0.2, 0.2, 0.2])


def test_eq8_calibration_from_open_and_closed_samples():
    sources = tuple((c,) for c in range(6))
    cal = HandCalibration.from_samples([[0.1] * 6, [0.3] * 6], [[0.9] * 6, [0.7] * 6], sources)
    assert cal.open == (0.2,) * 6 and cal.closed == pytest.approx((0.8,) * 6)
    np.testing.assert_allclose(hand_retarget([0.5] * 6, cal), [0.5] * 6, atol=1e-12)


def test_eq8_bad_signals_and_calibrations_name_the_field():
    with pytest.raises(ValueError, match="fingers: 2 signals, the hand calibration reads 6"):
        hand_retarget([0.1, 0.2], HandCalibration.glove())
    with pytest.raises(ValueError, match="fingers: contains NaN"):
        hand_retarget([0.1, np.nan, 0, 0, 0, 0], HandCalibration.glove())
    with pytest.raises(ValueError, match=r"closed\[index\]: open 0.5 and closed 0.5"):
        HandCalibration(tuple((c,) for c in range(6)), (0, 0, 0.5, 0, 0, 0), (1, 1, 0.5, 1, 1, 1))
    with pytest.raises(ValueError, match="sources: expected 6 entries"):
        HandCalibration(((0,),), (0.0,), (1.0,))
    with pytest.raises(ValueError, match="closed_signals: 3 signals"):
        HandCalibration.from_samples([0.0] * 6, [1.0] * 3, tuple((c,) for c in range(6)))
