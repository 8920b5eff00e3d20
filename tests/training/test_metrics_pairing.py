"""DTW, episode pairing cost C_pair (paper eq. (26)) with Hungarian assignment, frame pairing cost c(i, j) with the
progress window (paper eq. (27)), and the per-episode median then mean."""

import itertools

import numpy as np
import pytest

from training.metrics import (
    dtw, episode_cost_matrix, episode_pair_cost, euclidean_cost, frame_pair_cost, hungarian_pairs,
    median_then_mean, pair_frames,
)


def brute_force_min(c: np.ndarray, i: int = 0, j: int = 0) -> float:
    n, m = c.shape
    if (i, j) == (n - 1, m - 1):
        return c[i, j]
    nxt = [(i + di, j + dj) for di, dj in ((1, 1), (1, 0), (0, 1)) if i + di < n and j + dj < m]
    return c[i, j] + min(brute_force_min(c, a, b) for a, b in nxt)


def test_dtw_on_a_hand_computed_matrix():
    # accumulated: [[1,4,8],[3,2,5],[8,4,3]] -> the diagonal, total 3 over 3 cells
    r = dtw([[1, 3, 4], [2, 1, 3], [5, 2, 1]])
    assert r.path == [(0, 0), (1, 1), (2, 2)]
    assert (r.total, r.mean) == (3.0, 1.0)


def test_dtw_aligns_the_same_motion_at_another_speed():
    a, b = np.array([[0.0], [1.0], [2.0]]), np.array([[0.0], [1.0], [1.0], [2.0]])
    r = dtw(euclidean_cost(a, b))
    assert r.path == [(0, 0), (1, 1), (1, 2), (2, 3)]
    assert r.total == 0.0


def test_dtw_total_is_the_minimum_over_all_monotone_paths():
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = rng.uniform(0, 1, (rng.integers(1, 5), rng.integers(1, 6)))
        r = dtw(c)
        assert r.total == pytest.approx(brute_force_min(c))
        assert r.total == pytest.approx(sum(c[i, j] for i, j in r.path))
        steps = {(b[0] - a[0], b[1] - a[1]) for a, b in zip(r.path, r.path[1:])}
        assert steps <= {(1, 1), (1, 0), (0, 1)}


def test_dtw_avoids_forbidden_cells_and_says_when_none_is_left():
    inf = np.inf
    assert dtw([[0, 9, 9], [inf, 9, 0]]).path == [(0, 0), (0, 1), (1, 2)]
    with pytest.raises(ValueError, match="no monotone path"):
        dtw([[0, inf, 0], [0, inf, 0]])  # a forbidden column cannot be crossed


def test_eq26_pair_cost_adds_the_duration_penalty():
    z = np.zeros((4, 4))
    assert episode_pair_cost(z, z, 30, 60, lambda_dur=0.5) == pytest.approx(0.5 * np.log(2))
    v_e, v_r = np.zeros((1, 4)), np.array([[3.0, 4.0, 0.0, 0.0]])
    assert episode_pair_cost(v_e, v_r, 10, 10) == pytest.approx(5.0)
    assert episode_pair_cost(v_e, v_r, 20, 10, lambda_dur=2.0) == pytest.approx(5.0 + 2.0 * np.log(2))


def test_hungarian_on_a_small_known_matrix():
    c = np.array([[4, 1, 3], [2, 0, 5], [3, 2, 2]])
    pairs = hungarian_pairs(c)
    assert pairs == [(0, 1), (1, 0), (2, 2)]  # total 5; greedy (1,1) first would pay 6
    best = min(sum(c[i, p[i]] for i in range(3)) for p in itertools.permutations(range(3)))
    assert sum(c[i, j] for i, j in pairs) == best == 5


def test_episodes_pair_with_the_one_moving_the_same_way():
    t = np.linspace(0, 1, 40)[:, None]
    left = np.hstack([np.sin(6 * t), 0 * t, 0 * t, 0 * t])
    right = np.hstack([0 * t, 0 * t, np.sin(6 * t), 0 * t])
    cost = episode_cost_matrix([left, right], [right[::2], left[:30]])
    assert hungarian_pairs(cost) == [(0, 1), (1, 0)]


def test_eq27_frame_cost_and_its_progress_window():
    v_e, v_r = np.zeros((3, 4)), np.zeros((5, 4))
    v_e[1] = [3.0, 4.0, 0.0, 0.0]
    u_e, u_r = np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.1, 0.5, 0.9, 1.0])
    c = frame_pair_cost(v_e, v_r, u_e, u_r)
    assert c[0, 1] == pytest.approx(0.2 * 0.1)
    assert c[1, 2] == pytest.approx(5.0)
    assert np.isinf(c[0, 2]) and np.isinf(c[1, 1])  # |du| = 0.5 and 0.4 > 0.15
    r = dtw(c)
    assert r.path == [(0, 0), (0, 1), (1, 2), (2, 3), (2, 4)]  # the only path inside the window
    assert r.total == pytest.approx(5.04)


def test_window_keeps_every_frame_pair_within_015_progress():
    # ego moves early, robot late: unconstrained DTW matches the bursts across half an episode, the window not
    n = 181
    v_e, v_r = np.zeros((n, 4)), np.zeros((n, 4))
    v_e[20:50, 0], v_r[120:150, 0] = 2.0, 2.0
    free = pair_frames(v_e, v_r, window=1.0)
    u = lambda f: (np.asarray(f) / n)  # noqa: E731  (frames 1..n of an episode of n + 1 frames)
    assert np.max(np.abs(u(free.frames_ego) - u(free.frames_robot))) > 0.15
    win = pair_frames(v_e, v_r)
    assert np.max(np.abs(u(win.frames_ego) - u(win.frames_robot))) <= 0.15 + 1e-12
    assert np.all(np.diff(win.frames_ego) >= 0) and np.all(np.diff(win.frames_robot) >= 0)


def test_frames_are_sampled_every_15_and_identical_episodes_pair_diagonally():
    v = np.random.default_rng(5).uniform(0, 3, (61, 4))  # an episode of 62 frames; profile rows are frames 1..61
    fp = pair_frames(v, v)
    assert fp.frames_ego == fp.frames_robot == [1, 16, 31, 46, 61]
    assert fp.mean_cost == 0.0


def test_median_per_episode_pair_then_unweighted_mean():
    assert median_then_mean([[1.0, 2.0, 10.0], [4.0]]) == pytest.approx(3.0)
    assert median_then_mean([[1.0, 2.0, 3.0, 4.0]]) == pytest.approx(2.5)
    with pytest.raises(ValueError, match=r"scores_per_pair\[1\]: no frame scores"):
        median_then_mean([[1.0], []])
