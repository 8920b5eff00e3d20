"""GeoFormer's nn.Modules: the predictors G_n, their cascade (paper eqs. (2)-(3), Appendix A eqs. (11)-(12) and
"Optimization") and its fused inference form. Inference on images is ``aligner.Aligner``; files, ``checkpoint``.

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
from training.geoformer.sl3 import sl3_exp_series, sl3_exp_series_lean
from training.geoformer.warp import warp, warp_lean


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


ONEDNN_CONV_RELU = torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise_")


class FusedCascade(nn.Module):
    """Inference-only form of a trained ``GeoFormer`` with the same outputs (within float rounding, < 1e-4).

    - NHWC (channels-last) convolutions; each scale's input lives in one preallocated NHWC buffer whose channels
      are [features, pooled ego, pooled warped robot] (the order of the concatenation), so there is no ``cat``;
    - on CPU (oneDNN) each conv + ReLU is one fused oneDNN primitive with weights packed once into oneDNN's
      blocked layout, writing straight into its slot of the next buffer (no output allocation, no ReLU pass);
      elsewhere conv, then ReLU into the slot;
    - the ego half of the image pyramid is pooled once per frame and shared by all N predictors; the warped robot
      pyramid is pooled from dense NCHW tensors, then written into its slots;
    - buffers of odd-sized scales carry one zero row/column: TF SAME padding for the conv and ST-GAN's zero-padded
      pooling both read it, with no ``pad`` copies;
    - the FC weights are permuted once to the NHWC flatten order (the flatten is a view before the big GEMV);
    - the warp and the exponential in their lean forms (``warp.warp_lean``, ``sl3.sl3_exp_series_lean``).
    The packed and permuted weights are copies taken here: build the cascade after the weights are final.
    Buffers are reused between calls (per batch size): one call at a time per instance (the service locks).
    """

    def __init__(self, model: GeoFormer, micro_batch: int = 8):
        super().__init__()
        self.cfg, self.micro_batch = model.cfg, micro_batch
        self.model = model.eval()
        self.fc_weights = []  # per predictor: the FC weight transposed, (K, fc_dim), rows in NHWC flatten order
        levels = len(self.cfg.widths)
        self.sizes = [(same_size(self.cfg.height, k), same_size(self.cfg.width, k)) for k in range(levels + 1)]
        self.padded = [(h + h % 2, w + w % 2) for h, w in self.sizes]
        h5, w5 = self.sizes[-1]
        for pred in model.predictors:
            w = pred.fc.weight.detach()
            cin = w.shape[1] // (h5 * w5)
            self.fc_weights.append(w.view(-1, cin, h5, w5).permute(2, 3, 1, 0).reshape(-1, w.shape[0]).contiguous())
            pred.convs.to(memory_format=torch.channels_last)
        self._packed: list[list[torch.Tensor]] | None = None
        self._buffers: dict[tuple, list[torch.Tensor]] = {}
        self.eval()

    def packed_weights(self) -> list[list[torch.Tensor]]:
        """oneDNN-packed conv weights per predictor (CPU float32), made on first use."""
        if self._packed is None:
            self._packed = [[torch.ops.mkldnn._reorder_convolution_weight(
                conv.weight.detach(), [1, 1], [2, 2], [1, 1], 1, [1, conv.in_channels, *self.padded[k]])
                for k, conv in enumerate(pred.convs)] for pred in self.model.predictors]
        return self._packed

    def buffers(self, batch: int, dtype: torch.dtype, device: torch.device) -> list[torch.Tensor]:
        """The per-scale NHWC buffers for ``batch`` frames, made once and reused."""
        key = (batch, dtype, device)
        if key not in self._buffers:
            if len(self._buffers) >= 4:
                self._buffers.clear()
            chans = [0, *self.cfg.widths]
            bufs = []
            for k, (h, w) in enumerate(self.sizes):
                hp, wp = (h, w) if k == len(self.sizes) - 1 else self.padded[k]  # the last is read by the FC only
                bufs.append(torch.zeros(batch, hp, wp, chans[k] + 6, dtype=dtype, device=device).permute(0, 3, 1, 2))
            self._buffers[key] = bufs
        return self._buffers[key]

    def slots(self, bufs: list[torch.Tensor]) -> tuple[list, list, list]:
        """Views into the buffers: conv outputs (scales 1..), ego images, warped-robot images (scales 0..)."""
        chans = [0, *self.cfg.widths]
        feats = [b[:, :c, :h, :w] for b, c, (h, w) in zip(bufs[1:], chans[1:], self.sizes[1:])]
        egos = [b[:, c:c + 3, :h, :w] for b, c, (h, w) in zip(bufs, chans, self.sizes)]
        robs = [b[:, c + 3:c + 6, :h, :w] for b, c, (h, w) in zip(bufs, chans, self.sizes)]
        return feats, egos, robs

    @staticmethod
    def pyramid_into(slots: list[torch.Tensor], img: torch.Tensor) -> None:
        """Write ``img`` (B, 3, H, W) and its zero-padded 2x2-pooled scales into the image slots of every scale."""
        for k, slot in enumerate(slots):
            if k:
                img = pool2x2(img)
            slot.copy_(img)

    @staticmethod
    def convs_into(bufs: list[torch.Tensor], feats: list[torch.Tensor], pred: Predictor, weights: list | None):
        """The five conv + ReLU of one predictor, each into its slot of the next buffer."""
        for conv, x, out, w in zip(pred.convs, bufs, feats, weights or [None] * len(feats)):
            if w is not None:  # relu(conv(x) + 0): oneDNN's conv with a fused add and ReLU, in place
                out.zero_()
                torch.ops.mkldnn._convolution_pointwise_.binary(out, x, w, conv.bias, [1, 1], [2, 2], [1, 1], 1,
                                                                 "add", 1.0, "relu", [], "")
            else:
                torch.clamp_min(conv(x), 0.0, out=out)

    @staticmethod
    def fc(top: torch.Tensor, pred: Predictor, fc_t: torch.Tensor) -> torch.Tensor:
        """The FC + ReLU + head on the last buffer (B, C, h, w) in NHWC memory -> Delta p (B, 8). One frame: a
        GEMV on the model's own weight (the activation flattened in NCHW order, a small copy); more: a GEMM on the
        transposed NHWC-ordered copy (the NHWC flatten is a view)."""
        if top.shape[0] == 1:
            hidden = F.linear(top.reshape(1, -1), pred.fc.weight, pred.fc.bias)
        else:
            hidden = torch.addmm(pred.fc.bias, top.permute(0, 2, 3, 1).reshape(top.shape[0], -1), fc_t)
        return pred.head(hidden.relu_())

    @torch.inference_mode()
    def forward(self, ego: torch.Tensor, rob: torch.Tensor) -> torch.Tensor:
        """Images at the model resolution (B, 3, H, W) -> p_N (B, 8), no perturbation. Warp, pyramid and convs run
        ``micro_batch`` frames at a time; the FC runs on the whole batch."""
        B = ego.shape[0]
        bufs = self.buffers(B, ego.dtype, ego.device)
        onednn = ONEDNN_CONV_RELU and ego.device.type == "cpu" and ego.dtype == torch.float32
        packed = self.packed_weights() if onednn else [None] * len(self.model.predictors)
        feats, egos, robs = self.slots(bufs)
        self.pyramid_into(egos, ego)  # the ego pyramid, once for all predictors
        chunks = [slice(i, min(i + self.micro_batch, B)) for i in range(0, B, self.micro_batch)]
        parts = [(bufs, feats, robs)] if len(chunks) == 1 else [self.parts(bufs, feats, robs, c) for c in chunks]
        p = torch.zeros(B, 8, dtype=ego.dtype, device=ego.device)
        for pred, fc_t, weights in zip(self.model.predictors, self.fc_weights, packed):
            T = sl3_exp_series_lean(p, self.cfg.exp_terms)
            for c, (b, f, r) in zip(chunks, parts):
                self.pyramid_into(r, warp_lean(rob[c], T[c]))
                self.convs_into(b, f, pred, weights)
            p = p + self.fc(bufs[-1], pred, fc_t)
        return p

    @staticmethod
    def parts(bufs, feats, robs, c: slice) -> tuple[list, list, list]:
        return [b[c] for b in bufs], [f[c] for f in feats], [r[c] for r in robs]
