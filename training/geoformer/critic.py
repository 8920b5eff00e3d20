"""The Wasserstein critic C (Appendix "Optimization"): fully convolutional, five 4x4 stride-2 convolutions (TF SAME
padding) of widths (32, 64, 128, 256, 512) with LeakyReLU(0.2), then a linear 3x3 convolution giving a spatial
score map; no normalisation; weights ~ N(0, 0.01^2), biases 0. ``score`` averages the map to one scalar per image.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from training.geoformer.config import GeoFormerConfig
from training.geoformer.model import init_gaussian, pad_odd


class Critic(nn.Module):
    def __init__(self, cfg: GeoFormerConfig):
        super().__init__()
        self.convs = nn.ModuleList()
        cin = 3
        for w in cfg.widths:
            self.convs.append(nn.Conv2d(cin, w, 4, stride=2, padding=1))
            cin = w
        self.score_map = nn.Conv2d(cin, 1, 3, stride=1, padding=1)
        init_gaussian(self, cfg.critic_init_std)

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] -> score map (B, 1, ceil(H/32), ceil(W/32))."""
        feat = img
        for conv in self.convs:
            feat = F.leaky_relu(conv(pad_odd(feat)), 0.2)
        return self.score_map(feat)

    def score(self, img: torch.Tensor) -> torch.Tensor:
        """C(I): one scalar per image (B,), the mean of the score map."""
        return self(img).mean(dim=(1, 2, 3))
