"""PSNR of paired frames, via ``kornia.metrics.psnr`` (the same function training.geoformer.evaluate uses).

Kept out of ``training.metrics``'s package import so the action metrics load without torch.
"""

from __future__ import annotations

import numpy as np
import torch
from kornia.metrics import psnr as kornia_psnr


def as_unit_image(name: str, img) -> torch.Tensor:
    """An (H, W, C) image (uint8 0..255 or float 0..1) as a float (1, C, H, W) tensor in [0, 1]."""
    a = np.asarray(img)
    if a.ndim != 3:
        raise ValueError(f"{name}: expected an (H, W, C) image, got shape {a.shape}")
    x = a.astype(np.float32) / 255.0 if a.dtype == np.uint8 else a.astype(np.float32)
    if not np.isfinite(x).all():
        raise ValueError(f"{name}: contains NaN or Inf")
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]


def psnr(pred, ref) -> float:
    """Peak signal-to-noise ratio in dB with peak 1 (uint8 images are scaled by 1/255); +inf if identical."""
    a, b = as_unit_image("pred", pred), as_unit_image("ref", ref)
    if a.shape != b.shape:
        raise ValueError(f"ref: shape {tuple(b.shape[1:])} differs from pred {tuple(a.shape[1:])}")
    return float(kornia_psnr(a, b, 1.0))
