"""GeoFormer's nn.Modules: the predictors G_n, their cascade (paper eqs. (2)-(3), Appendix A eqs. (11)-(12) and
"Optimization"). Their fused inference form is ``fused.FusedCascade``; inference on images ``aligner.Aligner``;
files ``checkpoint``.

Each predictor G_n: five 4x4 stride-2 convolutions (TF "SAME" padding, as the public ST-GAN code) of widths
(32, 64, 128, 256, 512), the average-pooled six-channel input [I_ego, I_rob^warp] concatenated to the features at
every scale, a 256-wide fully connected layer and a linear 8-dim head; ReLU everywhere but the output; no
normalisation; weights ~ N(0, 0.02^2), biases 0. The N predictors have independent parameters.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from training.geoformer.config import GeoFormerConfig
from training.geoformer.sl3 import sl3_exp_series
from training.geoformer.warp import warp


def same_size(n: int, levels: int) -> int:
    """Spatial size after ``levels`` stride-2 SAME convolutions: ceil(n / 2) each time."""
    for _ in range(levels):
        n = (n + 1) // 2
    return n


def pad_odd(x: torch.Tensor) -> torch.Tensor:
    """Extra bottom/right zero row/column for odd sizes: with padding=1 this is TF SAME for a 4x4 stride-2 conv."""
    h, w = x.shape[-2:]
    return F.pad(x, (0, w % 2, 0, h % 2)) if (h % 2 or w % 2) else x


def downsample(x: torch.Tensor) -> torch.Tensor:
    """ST-GAN's image pyramid step: zero-pad odd sizes, then 2x2 average pooling."""
    return F.avg_pool2d(pad_odd(x), 2)


def pool2x2(x: torch.Tensor) -> torch.Tensor:
    """``downsample`` with fewer passes (inference): the mean of the four 2x2 phases, summed in place."""
    x = pad_odd(x)
    out = x[..., ::2, ::2] + x[..., 1::2, ::2]
    out += x[..., ::2, 1::2]
    out += x[..., 1::2, 1::2]
    return out.mul_(0.25)


def init_gaussian(module: nn.Module, std: float) -> None:
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.normal_(m.weight, 0.0, std)
            nn.init.zeros_(m.bias)


class Predictor(nn.Module):
    """One refinement predictor G_n(I_ego, I_rob^warp) -> Delta p (B, 8)."""

    def __init__(self, cfg: GeoFormerConfig):
        super().__init__()
        self.convs = nn.ModuleList()
        cin = 6
        for w in cfg.widths:
            self.convs.append(nn.Conv2d(cin, w, 4, stride=2, padding=1))
            cin = w + 6
        levels = len(cfg.widths)
        self.flat_dim = cin * same_size(cfg.height, levels) * same_size(cfg.width, levels)
        self.fc = nn.Linear(self.flat_dim, cfg.fc_dim)
        self.head = nn.Linear(cfg.fc_dim, cfg.warp_dim)
        init_gaussian(self, cfg.predictor_init_std)

    def forward(self, ego: torch.Tensor, rob_warp: torch.Tensor) -> torch.Tensor:
        image = torch.cat([ego, rob_warp], 1)
        feat = image
        for conv in self.convs:
            feat = F.relu(conv(pad_odd(feat)))
            image = downsample(image)
            feat = torch.cat([feat, image], 1)
        hidden = F.relu(self.fc(feat.flatten(1)))
        return self.head(hidden)


class GeoFormer(nn.Module):
    """The cascade of paper eq. (3): p_n = p_{n-1} + G_n(I_ego, Warp(I_rob; T_{p_{n-1}})); the robot-to-ego warp is
    T = exp(P_{p_N}) (paper eq. (1))."""

    def __init__(self, cfg: GeoFormerConfig):
        super().__init__()
        self.cfg = cfg
        self.predictors = nn.ModuleList(Predictor(cfg) for _ in range(cfg.num_steps))

    def transform(self, p: torch.Tensor) -> torch.Tensor:
        """T_p by the paper's K_terms-term series (paper eq. (10), Appendix A)."""
        return sl3_exp_series(p, self.cfg.exp_terms)

    def refinement_step(self, n: int, ego: torch.Tensor, rob: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        """Paper eq. (3) (= eq. (12), Appendix A): Delta p_n = G_n(I_ego, Warp(I_rob; T_{p_{n-1}})), n = 0..N-1 here;
        ``p`` is p_{n-1} (B, 8). The cascade then sets p_n = p_{n-1} + Delta p_n."""
        return self.predictors[n](ego, warp(rob, self.transform(p)))

    def forward(self, ego: torch.Tensor, rob: torch.Tensor,
                p0: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """ego, rob: (B, 3, H_img, W_img) in [0, 1]. Returns (p_N (B, 8), the residuals Delta p_n (N, B, 8))."""
        expected = (3, self.cfg.height, self.cfg.width)
        if tuple(ego.shape[1:]) != expected or tuple(rob.shape[1:]) != expected:
            raise ValueError(f"GeoFormer wants (B, {expected}) images, got {tuple(ego.shape)} and {tuple(rob.shape)}")
        p = torch.zeros(ego.shape[0], 8, dtype=ego.dtype, device=ego.device) if p0 is None else p0
        deltas = []
        for n in range(len(self.predictors)):
            dp = self.refinement_step(n, ego, rob, p)
            deltas.append(dp)
            p = p + dp
        return p, torch.stack(deltas)

    def resize(self, img: torch.Tensor) -> torch.Tensor:
        """Bring (B, 3, h, w) images to the model resolution (antialiased bilinear); identity if already there."""
        size = (self.cfg.height, self.cfg.width)
        if tuple(img.shape[-2:]) == size:
            return img
        return F.interpolate(img, size=size, mode="bilinear", align_corners=False, antialias=True)
