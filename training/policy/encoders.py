"""Observation encoders of the policy: camera images, the language instruction, the joint state q, and flow time.

Each turns its input into tokens of width ``config.width`` that form the prefix the action expert attends to.
The instruction encoder is a hashed-token embedding trained with the policy (word uni- and bi-grams hashed with
CRC32 into ``vocab_buckets`` rows of an ``EmbeddingBag``): no pretrained language model, nothing downloaded.
"""

from __future__ import annotations

import math
import re
import zlib

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from training.policy.config import PolicyConfig

_WORD = re.compile(r"[a-z0-9]+")
EMPTY_TOKEN = "<empty>"


def hash_tokens(text: str, buckets: int, max_tokens: int) -> list[int]:
    """Bucket ids of the lower-cased word unigrams and bigrams of ``text`` (stable across processes)."""
    words = _WORD.findall(text.lower())
    grams = words + [f"{a} {b}" for a, b in zip(words, words[1:])]
    if not grams:
        grams = [EMPTY_TOKEN]
    return [zlib.crc32(g.encode()) % buckets for g in grams[:max_tokens]]


def resize_image(img: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Host-side resize shared by serving and training: RGB uint8 (H, W, 3) -> (hw[0], hw[1], 3) uint8, OpenCV area
    interpolation when shrinking; a no-op (no copy) when the size already matches.

    The inference server applies it before the model; a training data loader should too, so both feed the network
    identical pixels. ``ImageEncoder.preprocess`` still resizes any other size it is given (torch bilinear with
    antialiasing, e.g. on GPU), which is slower on CPU and numerically slightly different.
    """
    h, w = int(hw[0]), int(hw[1])
    if img.shape[0] == h and img.shape[1] == w:
        return img
    shrink = img.shape[0] >= h and img.shape[1] >= w
    return cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


class InstructionEncoder(nn.Module):
    """Instruction strings -> one token each (mean of hashed n-gram embeddings, then a projection)."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.buckets, self.max_tokens = cfg.vocab_buckets, cfg.max_tokens
        self.bag = nn.EmbeddingBag(cfg.vocab_buckets, cfg.width, mode="mean")
        self.proj = nn.Linear(cfg.width, cfg.width)
        nn.init.normal_(self.bag.weight, std=0.02)

    def forward(self, instructions: list[str], device: torch.device) -> torch.Tensor:
        ids, offsets = [], []
        for text in instructions:
            offsets.append(len(ids))
            ids.extend(hash_tokens(text, self.buckets, self.max_tokens))
        ids_t = torch.tensor(ids, dtype=torch.long, device=device)
        off_t = torch.tensor(offsets, dtype=torch.long, device=device)
        return self.proj(self.bag(ids_t, off_t)).unsqueeze(1)  # (B, 1, width)


def spatial_soft_argmax(logits: torch.Tensor, temperature: torch.Tensor | float = 1.0) -> torch.Tensor:
    """Keypoints of feature maps: (N, K, h, w) logits -> (N, K, 2) expected (x, y) under softmax(logits / T) over
    the h*w cells, cell centres on [-1, 1] (x left to right, y top to bottom; a single cell is at 0). Differentiable:
    the CNN learns maps that peak where the task's objects are (Levine et al. 2016; robomimic, Diffusion Policy)."""
    n, k, h, w = logits.shape
    p = torch.softmax(logits.flatten(2) / temperature, dim=-1).view(n, k, h, w)
    xs = torch.linspace(-1.0, 1.0, w, device=logits.device, dtype=p.dtype) if w > 1 else p.new_zeros(1)
    ys = torch.linspace(-1.0, 1.0, h, device=logits.device, dtype=p.dtype) if h > 1 else p.new_zeros(1)
    return torch.stack([(p.sum(2) * xs).sum(-1), (p.sum(3) * ys).sum(-1)], dim=-1)


class ImageEncoder(nn.Module):
    """A small CNN shared across the cameras; each camera becomes a grid of ``tokens_hw`` tokens (average-pooled
    features), plus, with ``keypoints`` > 0, one token of that many spatial-softmax keypoints.

    Input: RGB uint8 (B, H, W, 3) per camera at any resolution; resized (bilinear, antialiased) to ``input_hw``.
    """

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.input_hw, self.tokens_hw = tuple(cfg.input_hw), tuple(cfg.tokens_hw)
        layers, cin = [], 3
        for i, c in enumerate(cfg.cnn_channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(cin, c, k, stride=2, padding=k // 2), nn.GroupNorm(min(8, c // 4), c), nn.SiLU()]
            cin = c
        self.cnn = nn.Sequential(*layers)
        n_tok = self.tokens_hw[0] * self.tokens_hw[1]
        self.proj = nn.Linear(cin, cfg.width)
        self.keypoints = int(cfg.keypoints)
        if self.keypoints:
            self.kp_logits = nn.Conv2d(cin, self.keypoints, 1)
            self.kp_log_temp = nn.Parameter(torch.zeros(()))  # learned softmax temperature, starts at 1
            self.kp_proj = nn.Linear(2 * self.keypoints, cfg.width)
            n_tok += 1
        self.pos = nn.Parameter(torch.randn(n_tok, cfg.width) * 0.02)
        self.cam = nn.Parameter(torch.randn(len(cfg.cameras), cfg.width) * 0.02)

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 (N, H, W, 3) -> float (N, 3, h, w) in [-1, 1] at the encoder's input size."""
        x = images.permute(0, 3, 1, 2).float().div_(255.0)
        if tuple(x.shape[-2:]) != self.input_hw:
            x = F.interpolate(x, size=self.input_hw, mode="bilinear", antialias=True, align_corners=False)
        return x.mul_(2.0).sub_(1.0)

    def forward(self, per_camera: list[torch.Tensor]) -> torch.Tensor:
        """One uint8 (B, H, W, 3) tensor per camera (config order) -> tokens (B, n_cam * n_tok, width)."""
        b, n_cam = per_camera[0].shape[0], len(per_camera)
        same_size = all(t.shape == per_camera[0].shape for t in per_camera)
        if same_size:
            x = self.preprocess(torch.cat(per_camera, 0))
        else:
            x = torch.cat([self.preprocess(t) for t in per_camera], 0)
        feat = self.cnn(x)
        f = F.adaptive_avg_pool2d(feat, self.tokens_hw)  # (n_cam*B, C, th, tw)
        tok = self.proj(f.flatten(2).transpose(1, 2))  # (n_cam*B, th*tw, width)
        if self.keypoints:
            kp = spatial_soft_argmax(self.kp_logits(feat), self.kp_log_temp.exp())  # (n_cam*B, K, 2)
            tok = torch.cat([tok, self.kp_proj(kp.flatten(1)).unsqueeze(1)], dim=1)
        tok = tok + self.pos  # (n_cam*B, n_tok, width)
        tok = tok.view(n_cam, b, -1, tok.shape[-1]) + self.cam[:, None, None, :]
        return tok.permute(1, 0, 2, 3).reshape(b, -1, tok.shape[-1])


class StateEncoder(nn.Module):
    """Normalised joint state q (B, state_dim) -> one token."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(cfg.state_dim, cfg.width), nn.SiLU(), nn.Linear(cfg.width, cfg.width))

    def forward(self, q_norm: torch.Tensor) -> torch.Tensor:
        return self.mlp(q_norm).unsqueeze(1)


def sinusoidal_time_embedding(t: torch.Tensor, dim: int, min_period: float, max_period: float) -> torch.Tensor:
    """Sine-cosine embedding of flow time t in [0, 1], periods log-spaced in [min_period, max_period] (pi0)."""
    if dim % 2:
        raise ValueError(f"time embedding dim must be even, got {dim}")
    frac = torch.linspace(0.0, 1.0, dim // 2, device=t.device, dtype=torch.float32)
    period = min_period * (max_period / min_period) ** frac
    angle = t.float()[:, None] * (2.0 * math.pi / period)[None, :]
    return torch.cat([torch.sin(angle), torch.cos(angle)], dim=-1)
