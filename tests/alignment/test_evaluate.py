"""Evaluation against ground truth: metrics by hand, synthetic pairs with known homographies, the baselines, and
MuJoCo pairs (same state from the moving ego camera and the robot's top camera)."""

import math

import cv2
import numpy as np
import pytest
import torch

from training.geoformer.aligner import Aligner
from training.geoformer.baselines import OrbRansac, project_depth_inpaint
from training.geoformer.config import get_config
from training.geoformer.data import nominal_coverage, sim_pairs, synthetic_pairs, table_homography
from training.geoformer.evaluate import (dynamic_mask, evaluate_pairs, fill_from_reference, fill_unsupported,
                                        image_metrics, load_lpips, pose_warp)
from training.geoformer.model import GeoFormer


def test_psnr_ssim_by_hand():
    a = np.full((32, 32, 3), 100, np.uint8)
    b = a + np.uint8(round(0.1 * 255))  # every pixel off by 26/255
    m = image_metrics(a, b)
    assert m["psnr"] == pytest.approx(10 * math.log10(1 / (26 / 255) ** 2), abs=1e-3)
    assert image_metrics(a, a)["ssim"] == pytest.approx(1.0, abs=1e-6)


def test_lpips_is_reported_honestly():
    net, why = load_lpips()
    if net is None:
        assert "lpips" in why.lower() or "alexnet" in why.lower()
    else:  # weights present locally: identical images have zero distance
        img = np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8)
        assert image_metrics(img, img, net)["lpips"] == pytest.approx(0.0, abs=1e-6)


def test_synthetic_pairs_ground_truth_and_baselines():
    pairs = synthetic_pairs(4, 240, 320, seed=1)
    assert all(p["ego"].shape == p["robot"].shape == (240, 320, 3) for p in pairs)
    torch.manual_seed(0)
    aligner = Aligner(GeoFormer(get_config("tiny")), "cpu")
    table = evaluate_pairs(pairs, aligner)
    assert set(table) == {"raw", "geoformer", "geoformer_inpaint", "ground_truth_warp", "orb_ransac",
                          "project_inpaint"}
    assert table["geoformer_inpaint"]["psnr"] >= table["geoformer"]["psnr"] - 0.5  # only empty pixels change
    raw, gt = table["raw"]["psnr"], table["ground_truth_warp"]["psnr"]
    assert gt > raw + 10 and table["ground_truth_warp"]["ssim"] > 0.85  # the known T really aligns the views
    assert table["orb_ransac"]["success_rate"] == 1.0 and table["orb_ransac"]["psnr"] > raw + 5
    assert table["project_inpaint"]["psnr"] > raw  # calibrated to the nominal pose: better than raw
    assert all(np.isfinite(v) for row in table.values() for v in row.values())


def test_orb_ransac_recovers_a_known_homography():
    pair = synthetic_pairs(1, 240, 320, seed=2, jitter=0.0)[0]
    H = OrbRansac().homography(pair["ego"], pair["robot"])
    corners = np.array([[40, 40, 1], [280, 40, 1], [280, 200, 1], [40, 200, 1]], float).T
    proj = lambda M: (M @ corners)[:2] / (M @ corners)[2]  # noqa: E731
    err = np.linalg.norm(proj(H) - proj(pair["H_calib"]), axis=0)  # pixels, at the corners of the robot view
    assert err.mean() < 4.0 and err.max() < 10.0, err


def test_table_homography_identity_and_depth_projection_identity():
    pose = (np.array([0.3, 0.0, 1.0]), np.eye(3))  # a MuJoCo camera with identity orientation looks down (-z)
    H = table_homography(pose, pose, 50.0, 50.0, 60, 80)
    assert np.allclose(H / H[2, 2], np.eye(3), atol=1e-6)
    img = np.random.default_rng(0).integers(0, 255, (20, 30, 3), np.uint8)
    K = np.array([[30.0, 0, 15], [0, 30.0, 10], [0, 0, 1]])
    out = project_depth_inpaint(img, np.ones((20, 30)), K, K, np.eye(4), (20, 30))
    assert np.array_equal(out, img)


def test_nominal_coverage_by_hand():
    h, w = 40, 60
    assert nominal_coverage(np.eye(3), h, w) == 1.0  # the same view: every ego pixel lands inside
    # ego -> robot doubles about the centre: only the central half in each direction lands inside, a quarter
    c = np.array([[1, 0, -(w - 1) / 2], [0, 1, -(h - 1) / 2], [0, 0, 1]], float)
    zoom = np.linalg.inv(c) @ np.diag([2.0, 2.0, 1.0]) @ c
    assert nominal_coverage(zoom, h, w) == pytest.approx(0.25, abs=0.02)
    shift = np.array([[1, 0, w / 2], [0, 1, 0], [0, 0, 1]], float)  # half the canvas shifted out to the right
    assert nominal_coverage(shift, h, w) == pytest.approx(0.5, abs=0.02)


def test_sim_pairs_same_state_two_cameras():
    pairs = sim_pairs(2, 120, 160, tasks=("open_box",), seed=0)
    assert len(pairs) == 2 and pairs[0]["ego"].shape == (120, 160, 3) and pairs[0]["robot"].shape == (120, 160, 3)
    assert not np.array_equal(pairs[0]["ego"], pairs[1]["ego"])  # the head moved / the scene re-randomised
    table = evaluate_pairs(pairs)
    assert table["project_inpaint_true_pose"]["psnr"] > table["raw"]["psnr"]  # the calibrated projection helps
    assert table["true_pose_warp"]["psnr"] > table["raw"]["psnr"]             # eq. (5) with the true-pose T


def test_fill_unsupported_changes_only_the_empty_pixels():
    ego = np.full((40, 60, 3), 180, np.uint8)
    T = torch.tensor([[[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]]])  # ego shrunk into the centre
    aligned = Aligner.apply(ego, T)
    assert (aligned[0, 0] == 0).all() and (aligned[20, 30] == 180).all()
    filled = fill_unsupported(aligned, ego, T)
    assert np.array_equal(filled[20, 30], aligned[20, 30]) and filled[0, 0].min() > 100


def test_pose_warp_is_the_normalized_pixel_homography():
    H = np.array([[1.2, 0.1, -5.0], [0.0, 1.1, 3.0], [0.0, 0.0005, 1.0]])
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), np.uint8)
    ours = Aligner.apply(img, pose_warp(H, (48, 64))).astype(float)
    ref = cv2.warpPerspective(img, H, (64, 48), flags=cv2.INTER_LINEAR).astype(float)
    assert np.abs(ours - ref)[8:-8, 8:-8].mean() < 2.0


def test_fill_from_reference_fills_only_what_eq5_leaves_empty():
    ego = np.full((40, 60, 3), 180, np.uint8)
    ref = np.full((40, 60, 3), 60, np.uint8)
    T = torch.tensor([[[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]]])  # ego shrunk into the centre
    aligned = Aligner.apply(ego, T)
    filled = fill_from_reference(aligned, ego, T, ref)
    assert (filled[20, 30] == 180).all() and (filled[0, 0] == 60).all()


def test_dynamic_metrics_count_only_the_pixels_that_differ_from_the_reference():
    ref = np.full((32, 32, 3), 100, np.uint8)
    robot = ref.copy()
    robot[8:16, 8:16] = 250                      # the pair's own content
    mask = dynamic_mask(robot, ref, grow=1)
    assert mask.sum() == 64 and mask[10, 10] and not mask[0, 0]
    pred = ref.copy()                            # the static scene only: right everywhere but on the content
    m = image_metrics(pred, robot, dynamic=mask)
    assert m["psnr_dynamic"] == pytest.approx(10 * math.log10(1 / (150 / 255) ** 2), abs=1e-3)
    assert m["psnr"] > m["psnr_dynamic"] + 10
