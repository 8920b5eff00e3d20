"""The policy pi(o, l, q) -> A_t (paper Sec. III-B): observation encoders + a flow-matching action expert.

Layout (pi0-style, scaled down): the prefix holds image tokens of the three cameras (one CNN shared across them),
an instruction token and a state token; the suffix holds H action tokens (noisy chunk x_t mixed with the flow-time
embedding). A transformer runs both: prefix tokens attend only to the prefix, action tokens to the prefix and to
each other. The prefix therefore does not depend on x_t or t, so ``sample`` encodes the observation once, keeps
each layer's prefix keys/values, and runs only the action tokens at each of the N Euler steps.

Batch format (shared with training):
    images:      {camera: uint8 tensor (B, H, W, 3) RGB}   every camera of ``config.cameras``
    q:           float tensor (B, 24), the measured joint state (robot units)
    instruction: list of B strings
    actions:     float tensor (B, horizon, 24) in robot units          (``loss`` only)
    action_is_pad: optional bool tensor (B, horizon)                    (``loss`` only)
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from training.policy.config import PolicyConfig
from training.policy.encoders import ImageEncoder, InstructionEncoder, StateEncoder, sinusoidal_time_embedding
from training.policy.flow import euler_integrate, flow_interpolate, flow_matching_loss, sample_flow_time
from training.policy.stats import NormStats, denormalize_actions, normalize_actions



def check_noise_scale(v) -> float:
    """``noise_scale`` as a float in [0, 10]; ValueError naming it otherwise."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.0 <= v <= 10.0:
        raise ValueError(f"noise_scale: must be a number in [0, 10], got {v!r}")
    return float(v)

class Block(nn.Module):
    """Pre-norm transformer block whose attention can reuse cached prefix keys/values."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        d, self.heads = cfg.width, cfg.heads
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.qkv, self.out = nn.Linear(d, 3 * d), nn.Linear(d, d)
        self.mlp = nn.Sequential(nn.Linear(d, cfg.mlp_ratio * d), nn.GELU(approximate="tanh"),
                                 nn.Linear(cfg.mlp_ratio * d, d))
        self.drop = nn.Dropout(cfg.dropout)

    def _split(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        b, n, d = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        return q, k, v  # each (B, heads, n, d_head)

    def _finish(self, x: torch.Tensor, att: torch.Tensor) -> torch.Tensor:
        x = x + self.drop(self.out(att.transpose(1, 2).reshape(x.shape)))
        return x + self.drop(self.mlp(self.norm2(x)))

    def forward_prefix(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        q, k, v = self._split(x)
        return self._finish(x, F.scaled_dot_product_attention(q, k, v)), (k, v)

    def forward_suffix(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        q, k, v = self._split(x)
        k, v = torch.cat([kv[0], k], dim=2), torch.cat([kv[1], v], dim=2)
        return self._finish(x, F.scaled_dot_product_attention(q, k, v))


class PolicyModel(nn.Module):
    def __init__(self, config: PolicyConfig, stats: NormStats | None = None):
        super().__init__()
        self.config = cfg = config
        d = cfg.width
        self.images = ImageEncoder(cfg)
        self.instruction = InstructionEncoder(cfg)
        self.state = StateEncoder(cfg)
        self.action_in = nn.Linear(cfg.action_dim, d)
        self.time_mix = nn.Sequential(nn.Linear(2 * d, d), nn.SiLU(), nn.Linear(d, d))
        self.action_pos = nn.Parameter(torch.randn(cfg.horizon, d) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.depth))
        self.norm_out = nn.LayerNorm(d)
        self.action_out = nn.Linear(d, cfg.action_dim)
        for name in ("q_mean", "q_std", "action_mean", "action_std"):
            self.register_buffer(name, torch.zeros(cfg.action_dim))
        self.set_stats(stats or NormStats.from_limits())

    # ------------------------------------------------------------------ normalisation
    def set_stats(self, stats: NormStats) -> None:
        for name, value in stats.as_dict().items():
            getattr(self, name).copy_(torch.tensor(value, dtype=torch.float32))

    def stats(self) -> NormStats:
        return NormStats(*(getattr(self, n).detach().cpu().numpy() for n in
                           ("q_mean", "q_std", "action_mean", "action_std")))

    @property
    def device(self) -> torch.device:
        return self.action_pos.device

    # ------------------------------------------------------------------ the two halves
    def encode_prefix(self, batch: dict) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Observation -> per-layer (keys, values) of the prefix tokens."""
        dev, cfg = self.device, self.config
        missing = [c for c in cfg.cameras if c not in batch["images"]]
        if missing:
            raise KeyError(f"images: missing camera(s) {missing}; the policy needs {list(cfg.cameras)}")
        cams = [batch["images"][c].to(dev, non_blocking=True) for c in cfg.cameras]
        q = normalize_actions(batch["q"].to(dev, torch.float32), self.q_mean, self.q_std)
        x = torch.cat([self.images(cams), self.instruction(list(batch["instruction"]), dev), self.state(q)], dim=1)
        cache = []
        for blk in self.blocks:
            x, kv = blk.forward_prefix(x)
            cache.append(kv)
        return cache

    def velocity(self, x_t: torch.Tensor, t: torch.Tensor, cache: list) -> torch.Tensor:
        """v_theta(x_t, t | prefix): (B, H, d_a) normalised noisy chunk, t (B,) -> velocity (B, H, d_a)."""
        cfg = self.config
        temb = sinusoidal_time_embedding(t, cfg.width, cfg.time_min_period, cfg.time_max_period)
        a = self.action_in(x_t)
        h = self.time_mix(torch.cat([a, temb[:, None, :].expand_as(a)], dim=-1)) + self.action_pos
        for blk, kv in zip(self.blocks, cache):
            h = blk.forward_suffix(h, kv)
        return self.action_out(self.norm_out(h))

    # ------------------------------------------------------------------ training / inference
    def loss(self, batch: dict, generator: torch.Generator | None = None, noise: torch.Tensor | None = None,
             time: torch.Tensor | None = None) -> torch.Tensor:
        """Flow-matching loss (``flow_matching_loss``) on one batch, actions normalised with the stored stats
        (paper eq. (23), Appendix A). ``noise`` (B, H, d_a) and ``time`` (B,) are drawn from ``generator`` unless
        given (a trainer that shards one global batch over processes passes each sample's own draws)."""
        x1 = normalize_actions(batch["actions"].to(self.device, torch.float32), self.action_mean, self.action_std)
        b = x1.shape[0]
        if noise is None:
            noise = torch.randn(x1.shape, generator=generator, device=generator.device if generator else self.device)
        x0 = noise.to(self.device, torch.float32)
        if time is None:
            time = sample_flow_time(b, *self.config.time_beta, generator=generator, device=self.device)
        t = time.to(self.device, torch.float32)
        v = self.velocity(flow_interpolate(x0, x1, t), t, self.encode_prefix(batch))
        pad = batch.get("action_is_pad")
        return flow_matching_loss(v, x0, x1, None if pad is None else pad.to(self.device))

    def forward(self, batch: dict, noise: torch.Tensor | None = None, time: torch.Tensor | None = None) -> torch.Tensor:
        """The training loss (``loss``), so DistributedDataParallel can wrap the model."""
        return self.loss(batch, noise=noise, time=time)

    def sample(self, batch: dict, num_steps: int | None = None, generator: torch.Generator | None = None,
               noise: torch.Tensor | None = None, noise_scale: float = 1.0) -> torch.Tensor:
        """An action chunk (B, horizon, d_a) in robot units: Euler integration of the learned velocity field from
        Gaussian noise (drawn from ``generator`` unless ``noise`` (B, horizon, d_a) is given), multiplied by
        ``noise_scale`` (1: the training distribution; 0: every chunk starts from the noise's mean, so the policy
        is deterministic; in between: a lower sampling temperature)."""
        noise_scale = check_noise_scale(noise_scale)
        cfg = self.config
        cache = self.encode_prefix(batch)
        b = cache[0][0].shape[0]
        if noise is None:
            gdev = generator.device if generator is not None else self.device
            noise = torch.randn((b, cfg.horizon, cfg.action_dim), generator=generator, device=gdev)
        x0 = noise.to(self.device, torch.float32) * noise_scale
        x1 = euler_integrate(lambda x, t: self.velocity(x, t, cache), x0, num_steps or cfg.num_steps)
        return denormalize_actions(x1, self.action_mean, self.action_std)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
