"""Image augmentation for policy training: a random shift (replicate-padded crop) and brightness / contrast
jitter per sample, on uint8 (B, H, W, 3) tensors, drawn from a ``torch.Generator`` (seeded per step by the
trainer, so a resumed run augments its next batch the same way)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def augment_images(images: torch.Tensor, generator: torch.Generator, max_shift: int = 4,
                   brightness: float = 0.15, contrast: float = 0.15) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> uint8 (B, H, W, 3): each image shifted by up to ``max_shift`` pixels in x and y (edge
    pixels repeated), its brightness offset by up to +-``brightness`` and its contrast scaled by 1 +- ``contrast``
    (around its own mean). An all-zero image (a blank camera slot) stays all zero."""
    if images.dtype != torch.uint8 or images.dim() != 4 or images.shape[-1] != 3:
        raise ValueError(f"images: expected uint8 (B, H, W, 3), got {images.dtype} {tuple(images.shape)}")
    b, h, w, _ = images.shape
    x = images.permute(0, 3, 1, 2).float()
    blank = (x.flatten(1).amax(1) == 0)
    if max_shift > 0:
        p = int(max_shift)
        padded = F.pad(x, (p, p, p, p), mode="replicate")
        dx = torch.randint(0, 2 * p + 1, (b,), generator=generator)
        dy = torch.randint(0, 2 * p + 1, (b,), generator=generator)
        rows = (dy[:, None] + torch.arange(h)[None, :])  # (B, H)
        cols = (dx[:, None] + torch.arange(w)[None, :])  # (B, W)
        bi = torch.arange(b)[:, None, None]
        x = padded.permute(0, 2, 3, 1)[bi, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)
    gain = 1.0 + contrast * (2 * torch.rand(b, generator=generator) - 1)
    offset = 255.0 * brightness * (2 * torch.rand(b, generator=generator) - 1)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * gain[:, None, None, None] + mean + offset[:, None, None, None]
    x[blank] = 0.0
    return x.clamp_(0, 255).round_().to(torch.uint8).permute(0, 2, 3, 1).contiguous()
