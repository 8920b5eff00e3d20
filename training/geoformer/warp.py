"""Differentiable homography warps with kornia: Warp(I; T) (paper eq. (2) = eq. (11), Appendix A), the valid-support
mask and the composite (paper eq. (4) and eq. (13), Appendix A) and the inverse alignment of ego frames (paper
eq. (5) = eq. (14), Appendix A).

Convention (ST-GAN's): ``Warp(I; T)`` samples ``I`` at ``T x`` for every output position ``x``, with ``x`` in
normalized, corner-aligned coordinates ([-1, 1], pixel centres of the first/last column at -1/+1; kornia's
``normalize_homography`` with ``align_corners=True``). So the learned robot-to-ego warp ``T`` maps ego coordinates
to robot coordinates. Because ``T`` is normalized it applies unchanged at any resolution (coordinate scaling);
``pixel_matrices`` gives the equivalent pixel homographies in OpenCV's ``warpPerspective`` (forward) convention.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.geometry.conversions import denormalize_homography
from kornia.geometry.transform import homography_warp

_GRIDS: dict[tuple, torch.Tensor] = {}  # homogeneous base grids by (h, w, dtype, device), for the lean warps


def warp(img: torch.Tensor, T: torch.Tensor, dsize: tuple[int, int] | None = None) -> torch.Tensor:
    """Paper eq. (2) (= eq. (11), Appendix A): Warp(I; T), bilinear sampling of ``img`` (B, C, H, W) at ``T x``;
    outside the support is zero-padded. In the cascade ``T = T_{p_{n-1}}`` and ``I = I_rob``."""
    if img.ndim != 4 or T.shape != (img.shape[0], 3, 3):
        raise ValueError(f"warp wants img (B,C,H,W) and T (B,3,3), got {tuple(img.shape)} and {tuple(T.shape)}")
    dsize = tuple(img.shape[-2:]) if dsize is None else tuple(dsize)
    return homography_warp(img, T, dsize, mode="bilinear", padding_mode="zeros", align_corners=True,
                           normalized_coordinates=True)


def warp_with_mask(img: torch.Tensor, T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Paper eq. (13), Appendix A: (Warp(I; T), M_T = clip(Warp(1; T), 0, 1)), sampled in one batched call (C+1
    channels). The composite of the same equation is ``composite``."""
    ones = torch.ones_like(img[:, :1])
    out = warp(torch.cat([img, ones], 1), T)
    return out[:, :-1], out[:, -1:].clamp(0.0, 1.0)


def support_mask(T: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """M_T of paper eq. (13), Appendix A, alone: clip(Warp(1; T), 0, 1) at ``size`` = (h, w), shape (B, 1, h, w),
    1 where ``T x`` lies inside the source."""
    ones = torch.ones(T.shape[0], 1, *size, dtype=T.dtype, device=T.device)
    return warp(ones, T).clamp(0.0, 1.0)


def composite(rob_warp: torch.Tensor, mask: torch.Tensor, ego: torch.Tensor) -> torch.Tensor:
    """Paper eq. (4) (= the composite of eq. (13), Appendix A): I_rob+ego = M_T * I_rob^warp + (1 - M_T) * I_ego."""
    return mask * rob_warp + (1.0 - mask) * ego


def inverse_align(ego: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """Paper eq. (5) (= eq. (14), Appendix A): I_ego^align = Warp(M_T * I_ego; T^-1), at the resolution of ``ego``.

    ``T`` is the normalized robot-to-ego warp (B, 3, 3), predicted at any (fixed) model resolution.
    """
    mask = support_mask(T, tuple(ego.shape[-2:]))
    return warp(mask * ego, torch.linalg.inv(T))


def pixel_matrices(T: torch.Tensor, height: int, width: int) -> dict[str, torch.Tensor]:
    """The two pixel-coordinate homographies for an image of ``height`` x ``width``, OpenCV forward convention.

    ``robot_to_ego``: ``cv2.warpPerspective(robot, H, (w, h))`` reproduces Warp(I_rob; T).
    ``ego_to_robot``: ``cv2.warpPerspective(ego, H, (w, h))`` reproduces Warp(I_ego; T^-1) (paper eq. (5) without
    the mask).
    """
    sample_pix = denormalize_homography(T, (height, width), (height, width))  # output pixel -> source pixel
    return {"robot_to_ego": torch.linalg.inv(sample_pix), "ego_to_robot": sample_pix}


# ----------------------------------------------------------------------------------- lean forms (inference)
# The fused inference path's warps: the same sampling as ``warp`` / ``inverse_align`` (kornia), with fewer and
# larger ops: a cached homogeneous base grid, one batched matmul and one division per grid, and the support mask
# of eq. (13) in closed form (bilinear sampling of ones with zero padding is a product of two clamped ramps).
# Equal to the kornia forms within float rounding (tests/alignment/test_warp.py); meant for inference (no
# autograd care).

def base_grid(h: int, w: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(3, h * w) homogeneous normalized corner-aligned coordinates: rows x, y, 1, row-major pixels; cached."""
    key = (h, w, dtype, device)
    if key not in _GRIDS:
        if len(_GRIDS) >= 16:
            _GRIDS.clear()
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h, dtype=dtype, device=device),
                                torch.linspace(-1, 1, w, dtype=dtype, device=device), indexing="ij")
        _GRIDS[key] = torch.stack([xs.flatten(), ys.flatten(), torch.ones(h * w, dtype=dtype, device=device)])
    return _GRIDS[key]


def homography_planes(T: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, 2, h * w) sampling positions ``T x`` after the homogeneous division, x and y as dense planes."""
    pts = T @ base_grid(*size, T.dtype, T.device)  # (B, 3, h*w)
    z = pts[:, 2:]
    return pts[:, :2] / torch.where(z.abs() > 1e-8, z, 1.0)  # points at infinity left undivided, as kornia does


def homography_grid(T: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, h, w, 2) sampling positions ``T x`` for ``grid_sample`` (a strided view of the planes)."""
    return homography_planes(T, size).transpose(1, 2).unflatten(1, tuple(size))


def warp_lean(img: torch.Tensor, T: torch.Tensor, dsize: tuple[int, int] | None = None) -> torch.Tensor:
    """``warp`` (paper eq. (2)) in its lean form."""
    grid = homography_grid(T, tuple(img.shape[-2:]) if dsize is None else tuple(dsize))
    return F.grid_sample(img, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def support_mask_lean(T: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``support_mask`` (M_T of eq. (13)) in closed form: bilinear weight of the in-bounds neighbours of ``T x``,
    clamp(min(u + 1, w - u), 0, 1) * clamp(min(v + 1, h - v), 0, 1) in pixel units (u, v). (B, 1, h, w)."""
    h, w = size
    g = homography_planes(T, size)
    u, v = (g[:, 0] + 1) * (0.5 * (w - 1)), (g[:, 1] + 1) * (0.5 * (h - 1))
    mu = torch.minimum(u + 1, w - u).clamp_(0.0, 1.0)
    mv = torch.minimum(v + 1, h - v).clamp_(0.0, 1.0)
    return mu.mul_(mv).view(T.shape[0], 1, h, w)


def inverse_align_lean(ego: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """``inverse_align`` (paper eq. (5) = eq. (14), Appendix A) in its lean form."""
    masked = ego * support_mask_lean(T, tuple(ego.shape[-2:]))
    return warp_lean(masked, torch.linalg.inv(T))
