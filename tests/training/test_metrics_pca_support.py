"""PCA-support IoU on the shared 40 x 40 grid, paper eq. (24), Appendix A."""

import numpy as np
import pytest

from training.metrics import fit_pca2, iou_pca, occupied_cells, pca_support


def cells(shape, idx):
    g = np.zeros(shape, bool)
    for i, j in idx:
        g[i, j] = True
    return g


def test_eq24_iou_of_known_grids():
    a = cells((4, 4), [(0, 0), (0, 1), (1, 1)])
    b = cells((4, 4), [(1, 1), (2, 2), (0, 1), (3, 3)])
    assert iou_pca(a, b) == pytest.approx(2 / 5)  # |{(0,1),(1,1)}| / |5 cells|
    assert iou_pca(a, a) == 1.0
    assert iou_pca(a, cells((4, 4), [(3, 0)])) == 0.0


def test_iou_rejects_mismatched_or_empty_grids():
    with pytest.raises(ValueError, match="cells_robot: shape"):
        iou_pca(np.ones((2, 2), bool), np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="both empty"):
        iou_pca(np.zeros((2, 2), bool), np.zeros((2, 2), bool))


def test_points_fall_in_the_cells_that_contain_them():
    edges = (np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 2.0]))
    got = occupied_cells(np.array([[0.5, 0.5], [1.5, 0.2], [2.0, 2.0]]), edges)  # upper edge -> last cell
    np.testing.assert_array_equal(got, cells((2, 2), [(0, 0), (1, 0), (1, 1)]))


def test_hand_computed_support_on_the_40x40_grid():
    # both sets on coordinate 0 only: PC1 = that axis, PC2 carries no variance. Projections -1, 0 | 0, 1 over the
    # span [-1, 1] in 40 bins of 0.05: cells 0 and 20 for A, 20 and 39 (upper edge) for B -> IoU 1/3
    a, b = np.zeros((2, 24)), np.zeros((2, 24))
    a[:, 0], b[:, 0] = [-1.0, 0.0], [0.0, 1.0]
    s = pca_support(a, b)
    assert s.cells_a.shape == (40, 40)
    assert s.cells_a.sum() == 2 and s.cells_b.sum() == 2
    assert s.iou == pytest.approx(1 / 3)


def test_joint_pca_finds_the_shared_main_axis():
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 0.1, (400, 24)), rng.normal(0, 0.1, (400, 24))
    a[:, 5] += rng.normal(-3, 1, 400)
    b[:, 5] += rng.normal(3, 1, 400)
    pca = fit_pca2(a, b)
    assert abs(pca.axes[0, 5]) > 0.99
    assert pca.explained[0] > 0.9


def test_identical_sets_overlap_fully_and_separated_sets_not_at_all():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(300, 24))
    assert pca_support(x, x.copy()).iou == 1.0
    far = x.copy()
    far[:, 0] += 100.0
    assert pca_support(x, far).iou == 0.0
