"""Policy model configurations: frozen dataclasses in a named registry (``get_config("cpu-small")``).

``cpu-small`` (the default) is sized so one 50x24 chunk with 10 Euler steps takes well under 50 ms on two CPU cores
and trains on this machine; ``gpu-base`` is the same architecture scaled up for GPU training.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from shared.action_layout import ACTION_DIM, HORIZON

CAMERAS = ("top", "wrist_left", "wrist_right")


@dataclass(frozen=True)
class PolicyConfig:
    name: str = "cpu-small"
    # inputs
    cameras: tuple[str, ...] = CAMERAS
    camera_hw: tuple[int, int] = (240, 320)  # resolution the cameras deliver (observations must match)
    input_hw: tuple[int, int] = (96, 128)  # the image encoder's input; images are resized to it in the model
    state_dim: int = ACTION_DIM  # q, the measured joint state (paper eq. (6) layout)
    # outputs
    action_dim: int = ACTION_DIM
    horizon: int = HORIZON
    # image encoder: a small CNN shared across cameras (stride-2 stages), pooled to a token grid per camera
    cnn_channels: tuple[int, ...] = (16, 32, 64, 96)
    tokens_hw: tuple[int, int] = (2, 2)  # prefix tokens per camera = tokens_hw[0] * tokens_hw[1]
    # > 0: also one token per camera of this many spatial-softmax keypoints (expected image x, y of learned feature
    # maps): average-pooled tokens keep little of *where* things are (the pad), keypoints keep it as coordinates
    keypoints: int = 0
    # instruction: hashed word uni/bi-grams -> EmbeddingBag, trained with the policy (no external weights)
    vocab_buckets: int = 4096
    max_tokens: int = 32
    # transformer (prefix = observation tokens, suffix = action tokens attending to prefix + themselves)
    width: int = 128
    depth: int = 3
    heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    # flow matching
    num_steps: int = 10  # Euler integration steps at inference
    time_beta: tuple[float, float] = (1.5, 1.0)  # training-time distribution of (1 - t), pi0-style, favours noisy t
    time_min_period: float = 4e-3
    time_max_period: float = 4.0

    def __post_init__(self):
        if self.width % self.heads:
            raise ValueError(f"width {self.width} must be divisible by heads {self.heads}")
        if len(set(self.cameras)) != len(self.cameras) or not self.cameras:
            raise ValueError(f"cameras must be distinct and non-empty, got {self.cameras}")
        if self.keypoints < 0:
            raise ValueError(f"keypoints must be >= 0, got {self.keypoints}")
        if self.num_steps < 1 or self.horizon < 1:
            raise ValueError("num_steps and horizon must be >= 1")

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "PolicyConfig":
        raw = json.loads(text)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(raw) - known
        if unknown:
            raise ValueError(f"unknown policy config fields {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})


_CONFIGS: dict[str, PolicyConfig] = {
    "cpu-small": PolicyConfig(),
    # cpu-small with 32 spatial-softmax keypoints per camera (one more prefix token each; +0.9 % parameters)
    "cpu-small-kp": PolicyConfig(name="cpu-small-kp", keypoints=32),
    # cpu-small with each camera's 6x8 feature map pooled to 3x4 tokens instead of 2x2 (36 prefix image tokens, not
    # 12): a finer grid keeps more of where the pad is; the parameters grow by the 8 more position embeddings only
    "cpu-small-t34": PolicyConfig(name="cpu-small-t34", tokens_hw=(3, 4)),
    "gpu-base": PolicyConfig(
        name="gpu-base", input_hw=(224, 288), cnn_channels=(32, 64, 128, 256, 384), tokens_hw=(4, 4),
        vocab_buckets=32768, max_tokens=64, width=512, depth=8, heads=8, dropout=0.1,
    ),
    # a tiny one for fast unit tests of training code
    "test-tiny": PolicyConfig(name="test-tiny", input_hw=(48, 64), cnn_channels=(8, 16), tokens_hw=(1, 1),
                              vocab_buckets=256, width=32, depth=1, heads=2, mlp_ratio=2),
}


def get_config(name: str) -> PolicyConfig:
    """A registered config by name; an unknown name lists the valid ones."""
    try:
        return _CONFIGS[name]
    except KeyError:
        raise KeyError(f"unknown policy config {name!r}; valid: {', '.join(sorted(_CONFIGS))}") from None


def config_names() -> list[str]:
    return sorted(_CONFIGS)
