"""The whole pipeline's configuration (paper Alg. 1): which stage configs run, how much data of each source, how many
DAgger recoveries and evaluation rollouts. Frozen dataclasses in a named registry like every other config.

Data budgets scale the paper's per-task composition (1,000 task ego : 1,000 glove : 100 expert robot + 10 DAgger
robot trajectories, and a broad ego corpus much larger than the task sets) to what a 2-core machine generates and
trains on in hours; ``paper`` keeps the paper's numbers for a cluster.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from training.train.config import get_train_config


@dataclass(frozen=True)
class PipelineConfig:
    name: str
    stage1: str = "cpu-stage1"  # training.train configs
    stage2: str = "cpu-stage2"
    stage3: str = "cpu-stage3-short"  # 9/20 against cpu-stage3's 3/20 from the same stage 2 (train config notes)
    episodes: dict[str, int] = field(default_factory=lambda: {"HB": 200, "HT": 100, "G": 100, "R": 48})
    dagger_episodes: int = 8  # policy rollouts the DAgger collector runs (recoveries are kept when they succeed)
    eval_episodes: int = 20  # seeds 100000.. (with 10, one episode is 10 points of success rate)
    image_hw: tuple[int, int] = (96, 128)
    generate_workers: int = 1
    max_eval_steps: int | None = None  # None: each task's own limit
    # stage 2's GeoFormer: None aligns with the shipped model (trained on MuJoCo scene pools); a recipe name of
    # training.geoformer.config trains one on this task's unpaired HT-ego / R frames first (the "geoformer" step)
    geoformer_config: str | None = None
    geoformer_iterations: int = 300
    train_seed: int = 0  # every training stage's seed (a second seed of a row measures how much training moves it)

    def __post_init__(self):
        for name in ("stage1", "stage2", "stage3"):
            cfg = get_train_config(getattr(self, name))  # an unknown name fails here, listing the valid ones
            if cfg.stage != int(name[-1]):
                raise ValueError(f"{name}: config {cfg.name} is a stage-{cfg.stage} config")
        bad = {k: v for k, v in self.episodes.items() if k not in ("HB", "HT", "G", "R") or int(v) < 0}
        if bad or set(self.episodes) != {"HB", "HT", "G", "R"}:
            raise ValueError(f"episodes: need HB, HT, G, R counts >= 0, got {self.episodes}")
        if self.dagger_episodes < 0 or self.eval_episodes < 0:
            raise ValueError("dagger_episodes and eval_episodes must be >= 0")
        if isinstance(self.train_seed, bool) or not isinstance(self.train_seed, int) or self.train_seed < 0:
            raise ValueError(f"train_seed: must be an integer >= 0, got {self.train_seed!r}")
        object.__setattr__(self, "image_hw", tuple(self.image_hw))

    def with_(self, **changes) -> "PipelineConfig":
        return dataclasses.replace(self, **changes)


_CONFIGS = {c.name: c for c in (
    PipelineConfig(name="cpu"),
    PipelineConfig(name="paper", stage1="paper-stage1", stage2="paper-stage2", stage3="paper-stage3",
                   episodes={"HB": 20_000, "HT": 1000, "G": 1000, "R": 100}, dagger_episodes=10,
                   eval_episodes=30, image_hw=(224, 288), generate_workers=16, geoformer_config="default",
                   geoformer_iterations=5000),
    PipelineConfig(name="test", stage1="test-tiny-stage1", stage2="test-tiny-stage2", stage3="test-tiny-stage3",
                   episodes={"HB": 1, "HT": 1, "G": 1, "R": 1}, dagger_episodes=1, eval_episodes=1,
                   image_hw=(48, 64), max_eval_steps=40, geoformer_config="tiny-default", geoformer_iterations=2),
)}


def get_pipeline_config(name: str) -> PipelineConfig:
    try:
        return _CONFIGS[name]
    except KeyError:
        raise KeyError(f"unknown pipeline config {name!r}; valid: {', '.join(sorted(_CONFIGS))}") from None


def pipeline_config_names() -> list[str]:
    return sorted(_CONFIGS)
