"""Warp conventions (paper eq. (2)), the support mask M_T (eq. (13), Appendix A), OpenCV pixel equivalence, and the
inverse alignment (paper eq. (5) = eq. (14), Appendix A): by hand, and undoing a homography applied with OpenCV at
two resolutions."""

import cv2
import numpy as np
import pytest
import torch

from training.geoformer.aligner import Aligner
from training.geoformer.data import p_zoom, synthetic_world
from training.geoformer.sl3 import sl3_exp
from training.geoformer.warp import (
    composite, inverse_align, inverse_align_lean, pixel_matrices, support_mask, support_mask_lean, warp, warp_lean,
    warp_with_mask,
)


def scene(h, w, seed=0):
    return np.clip(synthetic_world(h, w, np.random.default_rng(seed)), 0, 255).astype(np.uint8)


def test_eq2_warp_of_a_one_pixel_shift_by_hand():
    # sample at x + 1 pixel (2 / (W - 1) in normalized, corner-aligned units): each column takes its right
    # neighbour's value, the last column falls outside the source and is zero
    w = 9
    ramp = torch.arange(1.0, w + 1).expand(1, 1, 4, w).contiguous()
    T = torch.tensor([[[1.0, 0, 2 / (w - 1)], [0, 1, 0], [0, 0, 1]]])
    out = warp(ramp, T)
    assert torch.allclose(out[0, 0, 0], torch.tensor([2.0, 3, 4, 5, 6, 7, 8, 9, 0]), atol=1e-4)


def test_eq5_inverse_align_of_a_one_pixel_shift_by_hand():
    # M_T = [1 x 8, 0]; M_T * I_ego = [1, 2, .., 8, 0]; Warp(.; T^-1) samples at x - 1: [0, 1, 2, .., 8]
    w = 9
    ego = torch.arange(1.0, w + 1).expand(1, 1, 4, w).contiguous()
    T = torch.tensor([[[1.0, 0, 2 / (w - 1)], [0, 1, 0], [0, 0, 1]]])
    assert torch.allclose(support_mask(T, (4, w))[0, 0, 0], torch.tensor([1.0] * 8 + [0.0]), atol=1e-4)
    aligned = inverse_align(ego, T)
    assert torch.allclose(aligned[0, 0, 0], torch.arange(0.0, w), atol=1e-4)


def test_eq13_warp_with_mask_and_composite_of_a_one_pixel_shift_by_hand():
    w = 9
    rob = torch.arange(1.0, w + 1).expand(1, 1, 4, w).contiguous()
    ego = torch.full_like(rob, 0.5)
    T = torch.tensor([[[1.0, 0, 2 / (w - 1)], [0, 1, 0], [0, 0, 1]]])
    rob_warp, mask = warp_with_mask(rob, T)
    assert torch.allclose(mask[0, 0, 0], torch.tensor([1.0] * 8 + [0.0]), atol=1e-4)
    # I_rob+ego = M_T * Warp(I_rob; T) + (1 - M_T) * I_ego: the robot's right neighbours, the ego where M_T = 0
    out = composite(rob_warp, mask, ego)
    assert torch.allclose(out[0, 0, 0], torch.tensor([2.0, 3, 4, 5, 6, 7, 8, 9, 0.5]), atol=1e-4)


def test_eq13_identity_warp_has_full_support():
    img = torch.rand(2, 3, 24, 32)
    T = torch.eye(3).expand(2, 3, 3).contiguous()
    out, mask = warp_with_mask(img, T)
    assert torch.allclose(out, img, atol=1e-5)
    assert torch.allclose(mask, torch.ones_like(mask))


def test_eq13_support_mask_of_a_half_width_shift_by_hand():
    # sample at x + 1 (normalized): the right half of the output falls outside the source -> coverage 1/2
    T = torch.tensor([[[1.0, 0, 1.0], [0, 1, 0], [0, 0, 1]]])
    m = support_mask(T, (8, 33))
    assert m.mean().item() == pytest.approx(0.5, abs=0.04)
    assert m[0, 0, :, :10].min() == 1.0 and m[0, 0, :, -10:].max() == 0.0


@pytest.mark.parametrize("size", [(60, 80), (120, 160)])
def test_pixel_matrix_reproduces_kornia_warp_in_opencv(size):
    h, w = size
    img = scene(h, w)
    T = sl3_exp(p_zoom(0.8, 0.1, -0.05, 0.03, 0.02))[None].float()
    ours = warp(torch.from_numpy(img).permute(2, 0, 1)[None].float(), T)[0].permute(1, 2, 0).numpy()
    H = pixel_matrices(T, h, w)["robot_to_ego"][0].double().numpy()
    theirs = cv2.warpPerspective(img.astype(np.float32), H, (w, h), flags=cv2.INTER_LINEAR)
    inner = (slice(2, -2), slice(2, -2))
    assert np.abs(ours[inner] - theirs[inner]).mean() < 0.5  # same sampling up to interpolation rounding


@pytest.mark.parametrize("size", [(240, 320), (480, 640)])
def test_eq5_inverse_align_undoes_opencv_homography(size):
    h, w = size
    robot = scene(h, w, seed=3)
    # a known robot-to-ego warp, normalized: zoom-in + shift + perspective; the same T serves both resolutions
    T = sl3_exp(p_zoom(0.7, 0.08, -0.05, 0.05, -0.03))[None].float()
    H_r2e = pixel_matrices(T, h, w)["robot_to_ego"][0].double().numpy()
    ego = cv2.warpPerspective(robot, H_r2e, (w, h), flags=cv2.INTER_LINEAR)
    aligned = Aligner.apply(ego, T)
    # where the ego frame saw the robot scene (computed with OpenCV, independent of the project), eroded 3 px
    seen = cv2.warpPerspective(np.full((h, w), 255, np.uint8), np.linalg.inv(H_r2e), (w, h),
                               flags=cv2.INTER_NEAREST) > 0
    seen = cv2.erode(seen.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert 0.3 < seen.mean() < 0.9
    err = np.abs(aligned.astype(float) - robot.astype(float))[seen].mean()
    raw = np.abs(ego.astype(float) - robot.astype(float))[seen].mean()
    assert err < 4.0, err        # two bilinear resamplings of a sharp-edged scene
    assert raw > 8 * err         # the unaligned frame is far off
    assert aligned[~cv2.dilate(seen.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)].max() == 0


def test_lean_warps_equal_the_kornia_forms():
    """The fused path's warp, closed-form support mask and inverse alignment: kornia's results within 1e-4 (of
    a [0, 1] image; measured ~2e-5), including a half-outside warp and a non-square image."""
    g = torch.Generator().manual_seed(4)
    p = torch.randn(5, 8, generator=g) * 0.15
    p[0] = torch.tensor([1.0, 0, 0, 0, 0, 0, 0, 0])  # half the output outside the source
    T = sl3_exp(p)
    img = torch.rand(5, 3, 45, 70, generator=g)
    assert (warp_lean(img, T) - warp(img, T)).abs().max() < 1e-4
    assert (support_mask_lean(T, (45, 70)) - support_mask(T, (45, 70))).abs().max() < 1e-4
    assert (inverse_align_lean(img, T) - inverse_align(img, T)).abs().max() < 1e-4
    assert (warp_lean(img, T, (30, 20)) - warp(img, T, (30, 20))).abs().max() < 1e-4
    # the one-pixel shift by hand (as eq. (2) and eq. (5) above)
    w = 9
    ramp = torch.arange(1.0, w + 1).expand(1, 1, 4, w).contiguous()
    S = torch.tensor([[[1.0, 0, 2 / (w - 1)], [0, 1, 0], [0, 0, 1]]])
    assert torch.allclose(warp_lean(ramp, S)[0, 0, 0], torch.tensor([2.0, 3, 4, 5, 6, 7, 8, 9, 0]), atol=1e-4)
    assert torch.allclose(inverse_align_lean(ramp, S)[0, 0, 0], torch.arange(0.0, w), atol=1e-4)
    # a horizon through the image (z = 0 on the middle row): left undivided as kornia does, no NaN
    H = torch.tensor([[[1.0, 0, 0], [0, 1, 0], [0, 1, 0]]])
    small = torch.rand(1, 3, 5, 7, generator=g)
    assert not warp_lean(small, H).isnan().any() and (warp_lean(small, H) - warp(small, H)).abs().max() < 1e-4
