"""Chunk blending, paper eq. (19), Appendix A: hand-computed values (N_ov = 1, 3, 49), the switch to the new chunk
after the window, and N_ov = H + t - t' as the executor computes it."""

from __future__ import annotations

import numpy as np
import pytest

from robot_runtime import ChunkExecutor, blend_chunks, overlap_steps


def test_overlap_steps_is_h_plus_t_minus_t_prime():
    assert overlap_steps(50, 0, 1) == 49
    assert overlap_steps(50, 10, 57) == 3
    assert overlap_steps(50, 0, 49) == 1
    assert overlap_steps(50, 0, 50) == 0
    assert overlap_steps(50, 0, 80) == 0
    with pytest.raises(ValueError):
        overlap_steps(50, 5, 4)


def test_blend_n_ov_1_is_the_midpoint():
    # eta_0 = 1 / 2
    np.testing.assert_allclose(blend_chunks([[2.0, -1.0]], [[4.0, 1.0]]), [[3.0, 0.0]])


def test_blend_n_ov_3_by_hand():
    # eta = 1/4, 2/4, 3/4: 0.75*4 + 0.25*0 = 3; 0.5*4 + 0.5*8 = 6; 0.25*4 + 0.75*(-4) = -2
    out = blend_chunks([[4.0], [4.0], [4.0]], [[0.0], [8.0], [-4.0]])
    np.testing.assert_allclose(out, [[3.0], [6.0], [-2.0]])


def test_blend_n_ov_49_by_hand():
    # eta_r = (r + 1) / 50: old 100, new 0 -> 100 - 2 (r + 1): 98, 96, ..., 50 at r = 24, ..., 2 at r = 48
    out = blend_chunks(np.full((49, 1), 100.0), np.zeros((49, 1)))[:, 0]
    assert out[0] == pytest.approx(98.0)
    assert out[1] == pytest.approx(96.0)
    assert out[24] == pytest.approx(50.0)
    assert out[48] == pytest.approx(2.0)
    np.testing.assert_allclose(out, 100.0 - 2.0 * np.arange(1, 50))


def test_blend_rejects_mismatched_slices():
    with pytest.raises(ValueError, match="N_ov, D"):
        blend_chunks(np.zeros((3, 2)), np.zeros((2, 2)))


@pytest.mark.parametrize("n_ov", [1, 3, 49])
def test_executor_blends_the_window_then_the_new_chunk_is_active(n_ov):
    h = 50
    old = np.full((h, 2), 10.0)
    new = np.stack([np.arange(h, dtype=float), -np.arange(h, dtype=float)], axis=1)
    ex = ChunkExecutor()
    assert ex.submit(old, first_tick=0, t_now=0, seq=7).accepted
    t_new = h - n_ov  # the new chunk arrives at t' with no latency: N_ov = H + 0 - t'
    for t in range(t_new):
        np.testing.assert_allclose(ex.action_at(t), old[t])
    res = ex.submit(new, first_tick=t_new, t_now=t_new, seq=8)
    assert res.accepted and res.n_overlap == n_ov and res.skipped == 0
    for r in range(n_ov):
        eta = (r + 1) / (n_ov + 1)
        np.testing.assert_allclose(ex.action_at(t_new + r), (1 - eta) * old[t_new + r] + eta * new[r])
        assert ex.active_seq == 7  # still the old chunk during the window
    np.testing.assert_allclose(ex.action_at(t_new + n_ov), new[n_ov])  # pure new chunk after it
    assert ex.active_seq == 8
    np.testing.assert_allclose(ex.action_at(t_new + h - 1), new[h - 1])
    assert ex.action_at(t_new + h) is None  # exhausted


def test_n_ov_3_executed_values_by_hand():
    # old chunk all 4.0 from tick 0 (H = 5); new chunk [0, 8, -4, 20, 30] arrives at t' = 2: N_ov = 5 + 0 - 2 = 3
    ex = ChunkExecutor()
    ex.submit(np.full((5, 1), 4.0), 0, 0, seq=1)
    ex.submit(np.array([[0.0], [8.0], [-4.0], [20.0], [30.0]]), 2, 2, seq=2)
    got = [float(ex.action_at(t)[0]) for t in range(2, 7)]
    assert got == pytest.approx([3.0, 6.0, -2.0, 20.0, 30.0])


@pytest.mark.parametrize("h_old, t_new, h_new", [(50, 1, 50), (50, 47, 50), (50, 10, 20), (5, 5, 50), (5, 9, 3)])
def test_the_executor_overlaps_by_overlap_steps(h_old, t_new, h_new):
    # the plan in force started at t = 0 with H = h_old steps; the new chunk arrives at t' = t_new
    ex = ChunkExecutor()
    ex.submit(np.zeros((h_old, 1)), 0, 0, seq=1)
    res = ex.submit(np.ones((h_new, 1)), t_new, t_new, seq=2)
    assert res.n_overlap == min(overlap_steps(h_old, 0, t_new), h_new)


def test_the_executor_refuses_a_chunk_before_the_plan_started():
    ex = ChunkExecutor()
    ex.submit(np.zeros((50, 1)), 10, 10, seq=1)
    with pytest.raises(ValueError, match="before the active chunk time"):
        ex.submit(np.ones((50, 1)), 5, 5, seq=2)
