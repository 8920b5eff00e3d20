"""PSNR of paired frames (kornia.metrics.psnr, the function the GeoFormer evaluation uses)."""

import numpy as np
import pytest

from training.metrics.image import psnr


def test_psnr_hand_computed():
    a = np.zeros((8, 6, 3), np.float32)
    assert psnr(a, a + 0.1) == pytest.approx(20.0, abs=1e-4)  # MSE 0.01 -> 10 log10(1 / 0.01)
    assert psnr(a, a) == np.inf


def test_uint8_frames_are_scaled_to_unit_peak():
    a = np.zeros((4, 4, 3), np.uint8)
    b = np.full((4, 4, 3), 51, np.uint8)  # 0.2 -> MSE 0.04 -> 13.98 dB
    assert psnr(a, b) == pytest.approx(10 * np.log10(1 / 0.04), abs=1e-3)


def test_mismatched_frames_name_the_field():
    with pytest.raises(ValueError, match="ref: shape"):
        psnr(np.zeros((4, 4, 3)), np.zeros((4, 5, 3)))
    with pytest.raises(ValueError, match="pred: expected an"):
        psnr(np.zeros((4, 4)), np.zeros((4, 4, 3)))
