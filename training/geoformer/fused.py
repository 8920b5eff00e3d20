"""The fused inference form of a trained ``GeoFormer`` (``model.GeoFormer``): the same outputs within float rounding
(< 1e-4, tests/alignment/test_model.py), fewer and larger operations. Used by ``aligner.Aligner`` and
bench/alignment.py.

Each conv of a predictor reads the concatenation [features, pooled ego, pooled warped robot] (paper eqs. (2)-(3)).
A conv is linear in its input, so here it is two convs that add up, never a ``cat``:

    relu(conv_W([f, img])) = relu(conv_{W_img}(img) + conv_{W_f}(f))

- the six image channels of every scale live in one dense NHWC (channels-last) buffer per scale, [ego, robot];
  the ego half is pooled once per frame and shared by all N predictors, the warped robot half is written per
  predictor; buffers of odd-sized scales carry one zero row/column (TF SAME padding for the conv and ST-GAN's
  zero-padded pooling both read it, no ``pad`` copies);
- on CPU (oneDNN, float32) the image conv writes a new dense NHWC tensor and the feature conv is accumulated into
  it with oneDNN's fused sum + ReLU post-ops, in place (weights packed once into oneDNN's blocked layout). Both
  operands are dense, which the fused path needs: a conv written into a channel slice of a wider buffer falls back
  to a plain conv, a copy, an add and a ReLU (profiled at batch 8: ~15 % of the conv time);
- the FC weight is split the same way (features | images) and permuted once to the NHWC flatten order, so the
  flatten is a view before the GEMM (one frame: a GEMV on the model's own weight, the input flattened in NCHW
  order, a small copy);
- the warp and the exponential in their lean forms (``warp.warp_lean``, ``sl3.sl3_exp_series_lean``); the first
  predictor reads the robot frame itself (p_0 = 0, so T = I and the warp is the identity).
The packed and split weights are copies taken here: build the cascade after the weights are final. Buffers are
reused between calls (per batch size): one call at a time per instance (the service locks).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from training.geoformer.model import GeoFormer, pool2x2, same_size
from training.geoformer.sl3 import sl3_exp_series_lean
from training.geoformer.warp import warp_lean

ONEDNN_CONV = torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_convolution_pointwise_")
CONV_ARGS = ([1, 1], [2, 2], [1, 1], 1)  # padding, stride, dilation, groups of every predictor conv


class FusedCascade(nn.Module):
    """Inference-only ``GeoFormer``: images at the model resolution (B, 3, H, W) -> p_N (B, 8), no perturbation."""

    def __init__(self, model: GeoFormer, micro_batch: int = 8):
        super().__init__()
        self.cfg, self.micro_batch = model.cfg, micro_batch
        self.model = model.eval()
        levels = len(self.cfg.widths)
        self.sizes = [(same_size(self.cfg.height, k), same_size(self.cfg.width, k)) for k in range(levels + 1)]
        self.padded = [(h + h % 2, w + w % 2) for h, w in self.sizes[:-1]] + [self.sizes[-1]]
        # per predictor, per conv: (W_f (None for the first conv, which reads images only), W_img, bias)
        self.conv_weights = [[(c.weight[:, :-6].detach().contiguous() if k else None,
                               c.weight[:, -6:].detach().contiguous(), c.bias.detach())
                              for k, c in enumerate(p.convs)] for p in model.predictors]
        h5, w5 = self.sizes[-1]
        self.fc_weights = []  # per predictor: (W_f, W_img) transposed, rows in NHWC flatten order
        for pred in model.predictors:
            w = pred.fc.weight.detach().view(pred.fc.out_features, -1, h5, w5)
            nhwc = lambda part: part.permute(2, 3, 1, 0).reshape(-1, w.shape[0]).contiguous()  # noqa: E731
            self.fc_weights.append((nhwc(w[:, :-6]), nhwc(w[:, -6:])))
        self._packed: list[list[tuple]] | None = None
        self._buffers: dict[tuple, tuple[list, dict]] = {}
        self.eval()

    def packed_weights(self) -> list[list[tuple]]:
        """oneDNN-packed (W_f, W_img) per conv and predictor (CPU float32), made on first use."""
        if self._packed is None:
            pack = lambda w, k: None if w is None else torch.ops.mkldnn._reorder_convolution_weight(  # noqa: E731
                w, *CONV_ARGS, [1, w.shape[1], *self.padded[k]])
            self._packed = [[(pack(wf, k), pack(wi, k), b) for k, (wf, wi, b) in enumerate(layers)]
                            for layers in self.conv_weights]
        return self._packed

    def buffers(self, batch: int, dtype: torch.dtype, device: torch.device) -> tuple[list, dict]:
        """(the per-scale NHWC image buffers (B, 6, H_k, W_k), zero-padded feature buffers of the odd scales by
        scale) for ``batch`` frames, made once and reused."""
        key = (batch, dtype, device)
        if key not in self._buffers:
            if len(self._buffers) >= 4:
                self._buffers.clear()
            nhwc = lambda c, h, w: torch.zeros(batch, h, w, c, dtype=dtype, device=device).permute(0, 3, 1, 2)  # noqa
            images = [nhwc(6, h, w) for h, w in self.padded]
            pads = {k: nhwc(self.cfg.widths[k - 1], *self.padded[k]) for k in range(1, len(self.cfg.widths))
                    if self.padded[k] != self.sizes[k]}
            self._buffers[key] = (images, pads)
        return self._buffers[key]

    def pyramid_into(self, images: list[torch.Tensor], img: torch.Tensor, half: int) -> None:
        """Write ``img`` (B, 3, H, W) and its zero-padded 2x2-pooled scales into channels 3 * half.. of every
        scale's image buffer (0: ego, 1: warped robot)."""
        for k, ((h, w), buf) in enumerate(zip(self.sizes, images)):
            if k:
                img = pool2x2(img)
            buf[:, 3 * half:3 * half + 3, :h, :w].copy_(img)

    def convs(self, images: list[torch.Tensor], pads: dict, layers: list[tuple], onednn: bool) -> torch.Tensor:
        """The convs + ReLU of one predictor on image buffers -> the last features (B, C, h, w), dense NHWC."""
        f = None
        for k, (wf, wi, b) in enumerate(layers):
            if k in pads:  # an odd-sized scale: the features into the buffer with the zero row/column
                h, w = self.sizes[k]
                pads[k][:, :, :h, :w].copy_(f)
                f = pads[k]
            if onednn:
                y = torch.ops.mkldnn._convolution_pointwise(images[k], wi, b, *CONV_ARGS, "none" if k else "relu",
                                                            [], "")
                if k:  # y = relu(y + conv(f)): oneDNN's sum + ReLU post-ops, in place
                    torch.ops.mkldnn._convolution_pointwise_.binary(y, f, wf, None, *CONV_ARGS, "add", 1.0,
                                                                     "relu", [], "")
            else:
                y = F.conv2d(images[k], wi, b, 2, 1)
                if k:
                    y += F.conv2d(f, wf, None, 2, 1)
                y = y.relu_()
            f = y
        return f

    @staticmethod
    def fc(top: torch.Tensor, img: torch.Tensor, pred, fc_w: tuple) -> torch.Tensor:
        """FC + ReLU + head on the last features (B, C, h, w) and images (B, 6, h, w), NHWC -> Delta p (B, 8)."""
        B = top.shape[0]
        if B == 1:
            hidden = F.linear(torch.cat([top, img], 1).reshape(1, -1), pred.fc.weight, pred.fc.bias)
        else:
            flat = lambda x: x.permute(0, 2, 3, 1).reshape(B, -1)  # noqa: E731  (a view for dense NHWC)
            hidden = torch.addmm(pred.fc.bias, flat(top), fc_w[0]).addmm_(flat(img), fc_w[1])
        return pred.head(hidden.relu_())

    @torch.inference_mode()
    def forward(self, ego: torch.Tensor, rob: torch.Tensor) -> torch.Tensor:
        """Warp, pyramid and convs run ``micro_batch`` frames at a time; the FC runs on the whole batch."""
        B = ego.shape[0]
        images, pads = self.buffers(B, ego.dtype, ego.device)
        onednn = ONEDNN_CONV and ego.device.type == "cpu" and ego.dtype == torch.float32
        weights = self.packed_weights() if onednn else self.conv_weights
        self.pyramid_into(images, ego, 0)  # the ego pyramid, once for all predictors
        chunks = [slice(i, min(i + self.micro_batch, B)) for i in range(0, B, self.micro_batch)]
        p = torch.zeros(B, 8, dtype=ego.dtype, device=ego.device)
        for n, (pred, fc_w, layers) in enumerate(zip(self.model.predictors, self.fc_weights, weights)):
            T = sl3_exp_series_lean(p, self.cfg.exp_terms)
            tops = []
            for c in chunks:
                imgs = images if len(chunks) == 1 else [b[c] for b in images]
                # p_0 = 0: T = exp(0) = I and Warp(I_rob; I) = I_rob (corner-aligned sampling at the pixel centres)
                self.pyramid_into(imgs, rob[c] if n == 0 else warp_lean(rob[c], T[c]), 1)
                tops.append(self.convs(imgs, pads if len(chunks) == 1 else {k: v[c] for k, v in pads.items()},
                                       layers, onednn))
            top = tops[0] if len(tops) == 1 else torch.cat(tops)
            p = p + self.fc(top, images[-1], pred, fc_w)
        return p
