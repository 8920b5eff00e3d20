"""GeoFormer configuration: one frozen dataclass (defaults = the paper's hyperparameter table) and a named registry.

``get_config(name)`` returns a registered config; an unknown name raises ``KeyError`` listing the valid ones.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

GATE_ON = ("history", "current")
ADV_SCALE = ("none", "rms")


@dataclass(frozen=True)
class GeoFormerConfig:
    # architecture (Appendix "Optimization" + table)
    height: int = 240                      # input resolution H_img
    width: int = 320                       # input resolution W_img
    warp_dim: int = 8                      # transformation dimension (homography)
    num_steps: int = 5                     # refinement steps N (independent predictors)
    exp_terms: int = 20                    # retained exponential-series terms K_terms
    widths: tuple[int, ...] = (32, 64, 128, 256, 512)
    fc_dim: int = 256
    predictor_init_std: float = 0.02
    critic_init_std: float = 0.01
    # training (table)
    iterations: int = 5000
    batch_size: int = 8
    lr_predictor: float = 1e-6
    lr_critic: float = 1e-6
    adam_betas: tuple[float, float] = (0.5, 0.999)
    perturb_std: float = 0.1               # sigma_pert
    lambda_disp: float = 0.5
    lambda_grad: float = 10.0
    lambda_cov: float = 1.0
    coverage_min: float = 0.4
    coverage_max: float = 0.8
    predictor_updates: int = 1
    max_critic_updates: int = 2
    critic_margin: float = 0.3             # tau_C
    grad_clip: float = 5.0
    # not in the paper's table (implementation choices)
    history_size: int = 128                # composites kept for critic updates
    gate_on: str = "history"               # the gate's s_fake: "history" composites or the "current" batch's
    adv_scale: str = "none"                # "none" (paper) | "rms": L_adv and the gate in per-pixel units
    ema_decay: float = 0.0                 # > 0: evaluate, select and ship an EMA of the predictor's weights
    log_every: int = 50
    eval_every: int = 500
    checkpoint_every: int = 1000
    seed: int = 0

    def __post_init__(self) -> None:
        if self.height < 32 or self.width < 32:
            raise ValueError(f"height/width must be >= 32 (five stride-2 convs), got {self.height}x{self.width}")
        if self.warp_dim != 8:
            raise ValueError(f"warp_dim: only the 8-parameter homography is implemented, got {self.warp_dim}")
        if self.num_steps < 1 or self.exp_terms < 2:
            raise ValueError("num_steps must be >= 1 and exp_terms >= 2")
        if self.gate_on not in GATE_ON:
            raise ValueError(f"gate_on must be one of {GATE_ON}, got {self.gate_on!r}")
        if self.adv_scale not in ADV_SCALE:
            raise ValueError(f"adv_scale must be one of {ADV_SCALE}, got {self.adv_scale!r}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if not 0.0 <= self.coverage_min <= self.coverage_max <= 1.0:
            raise ValueError(f"coverage interval must satisfy 0 <= min <= max <= 1, got "
                             f"[{self.coverage_min}, {self.coverage_max}]")

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "GeoFormerConfig":
        raw = json.loads(text)
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(raw) - set(known))
        if unknown:
            raise ValueError(f"unknown GeoFormerConfig fields {unknown}")
        for k, v in raw.items():
            if isinstance(v, list):
                raw[k] = tuple(v)
        return cls(**raw)

    def replace(self, **changes) -> "GeoFormerConfig":
        return dataclasses.replace(self, **changes)


_REGISTRY: dict[str, GeoFormerConfig] = {
    # the paper's table
    "paper": GeoFormerConfig(),
    # fast settings for tests and demos: tiny images, few steps, larger learning rates
    "tiny": GeoFormerConfig(height=48, width=64, widths=(8, 16, 32, 32, 64), fc_dim=32, iterations=60,
                            batch_size=4, lr_predictor=2e-3, lr_critic=2e-3, history_size=32, log_every=10,
                            eval_every=30, checkpoint_every=30),
    # the default recipe's fixes at the tiny size (tests; no EMA: it would lag a 60-step run)
    "tiny-default": GeoFormerConfig(height=48, width=64, widths=(8, 16, 32, 32, 64), fc_dim=32, iterations=60,
                                    batch_size=4, lr_predictor=2e-3, lr_critic=2e-3, history_size=32,
                                    gate_on="current", adv_scale="rms", log_every=10, eval_every=10,
                                    checkpoint_every=30),
    # the paper's architecture at the paper's resolution, with learning rates that move within a short sim run
    "sim": GeoFormerConfig(lr_predictor=1e-4, lr_critic=1e-4, iterations=2000),
    # a CPU-sized variant (half resolution, half widths): ~0.4 s/step on 2 cores instead of ~13 s; in the paper's
    # raw critic units it diverges within ~100 iterations (docs/geoformer_study.md): train "default" instead
    "sim-small": GeoFormerConfig(height=120, width=160, widths=(16, 32, 64, 128, 256), fc_dim=128,
                                 lr_predictor=1e-4, lr_critic=1e-4, iterations=600, log_every=50, eval_every=100,
                                 checkpoint_every=200),
    # the shipped recipe (docs/geoformer_study.md): sim-small with the adversarial term and the score-margin gate
    # in per-pixel critic units and the gate read on the current composites
    "default": GeoFormerConfig(height=120, width=160, widths=(16, 32, 64, 128, 256), fc_dim=128,
                               lr_predictor=1e-4, lr_critic=1e-4, gate_on="current", adv_scale="rms",
                               ema_decay=0.99, iterations=300, log_every=50, eval_every=50, checkpoint_every=100),
}


def get_config(name: str) -> GeoFormerConfig:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown GeoFormer config {name!r}; valid: {sorted(_REGISTRY)}") from None


def config_names() -> list[str]:
    return sorted(_REGISTRY)
