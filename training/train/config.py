"""Training-run configurations of the 3-stage pipeline (paper Alg. 1, Appendix "Policy Training Hyperparameters"):
frozen dataclasses in a named registry, like the model configs.

    cfg = get_train_config("cpu-stage3")
    cfg.with_(steps=2000)          # a variant (still frozen, still validated)

The ``paper-stage*`` entries are the paper's tables as they stand (global batch, cosine schedule with warmup, peak
and final learning rates, steps) for GPU clusters; the ``cpu-*`` entries are scaled so a stage finishes within a
working period on a 2-core machine; ``test-tiny-*`` run in seconds for the tests. Every stage trains the same
flow-matching loss in the same action space (paper eq. (6)); only the data mix and the schedule change.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

from training.data.mixes import check_weights, get_mix

# The policy's camera slots, filled from what each source recorded: the ego view of HB / HT fills "top" (the robot
# head camera the ego view stands in for); sources without wrist cameras leave those slots blank (zeros).
DEFAULT_SLOTS: dict[str, tuple[str, ...]] = {"top": ("top", "ego"), "wrist_left": ("wrist_left",),
                                             "wrist_right": ("wrist_right",)}


@dataclass(frozen=True)
class TrainConfig:
    name: str
    stage: int  # 1 Human-to-Robot (HB), 2 human-robot co-training (HT, G, R), 3 robot-domain refinement (R + DAgger)
    model: str = "cpu-small"  # training.policy.config name (a stage initialised from a checkpoint keeps its model)
    mix: dict[str, float] = field(default_factory=lambda: {"R": 1.0})  # per-source weights of each batch
    batch_size: int = 32  # global: split evenly over DDP processes
    steps: int = 4000
    warmup_steps: int = 200
    peak_lr: float = 3e-4
    final_lr: float = 3e-5
    decay_steps: int | None = None  # cosine decay ends here (None: at ``steps``), then the final lr holds
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    ema_decay: float = 0.999  # > 0: the checkpoint ships an EMA of the weights (warmed up: min(d, (1+k)/(10+k)))
    drop_failed: bool = True  # leave out episodes whose meta says success: false (a failed scripted demo)
    augment: bool = True  # image shift + colour jitter (training.train.augment)
    aug_shift_px: int = 4  # the shift's largest offset in pixels (0: colour jitter only)
    seed: int = 0
    num_workers: int = 1  # DataLoader processes decoding frames
    save_every: int = 500  # resume state + checkpoint every N steps (and at the end)
    log_every: int = 20
    slots: dict[str, tuple[str, ...]] = field(default_factory=lambda: dict(DEFAULT_SLOTS))

    def __post_init__(self):
        if self.stage not in (1, 2, 3):
            raise ValueError(f"stage: expected 1, 2 or 3, got {self.stage}")
        object.__setattr__(self, "mix", check_weights(self.mix))
        if int(self.aug_shift_px) < 0:
            raise ValueError(f"aug_shift_px: must be >= 0, got {self.aug_shift_px}")
        for name in ("batch_size", "steps", "save_every", "log_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if self.warmup_steps < 0 or self.num_workers < 0:
            raise ValueError("warmup_steps and num_workers must be >= 0")
        if not (self.peak_lr > 0 and 0 <= self.final_lr <= self.peak_lr):
            raise ValueError(f"learning rates: need peak_lr > 0 and 0 <= final_lr <= peak_lr, "
                             f"got {self.peak_lr}, {self.final_lr}")
        if self.decay_steps is not None and self.decay_steps <= self.warmup_steps:
            raise ValueError(f"decay_steps ({self.decay_steps}) must exceed warmup_steps ({self.warmup_steps})")
        object.__setattr__(self, "slots", {k: tuple(v) for k, v in self.slots.items()})

    @property
    def decay_end(self) -> int:
        return self.steps if self.decay_steps is None else self.decay_steps

    def with_(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "TrainConfig":
        raw = json.loads(text)
        known = {f.name for f in dataclasses.fields(cls)}
        if set(raw) - known:
            raise ValueError(f"unknown train config fields {sorted(set(raw) - known)}")
        return cls(**raw)


def _paper(stage: int, mix: str, batch: int, steps: int, warmup: int, peak: float) -> TrainConfig:
    return TrainConfig(name=f"paper-stage{stage}", stage=stage, model="gpu-base", mix=get_mix(mix), batch_size=batch,
                       steps=steps, warmup_steps=warmup, peak_lr=peak, final_lr=peak / 10, decay_steps=steps,
                       num_workers=8, save_every=5000, log_every=100)


_STAGE2 = {"HT": 1.0, "G": 1.0, "R": 1.0}  # "each Stage 2 batch maintains an approximately 1:1:1 ratio"

_CONFIGS: dict[str, TrainConfig] = {c.name: c for c in (
    # Paper Appendix tables: stage 1 on 32 GPUs, stages 2 and 3 on 8; batch sizes are global.
    _paper(1, "stage1_broad_ego", 512, 100_000, 5_000, 7.0e-5),
    _paper(2, "uniform", 128, 50_000, 2_800, 3.5e-5).with_(mix=_STAGE2),
    _paper(3, "stage3_robot", 128, 50_000, 2_800, 2.5e-5),
    # 2-core CPU scale: the cpu-small model from scratch takes a larger learning rate than the paper's fine-tuning.
    TrainConfig(name="cpu-stage1", stage=1, mix={"HB": 1.0}, steps=6000, warmup_steps=300, peak_lr=3e-4,
                final_lr=3e-5),
    TrainConfig(name="cpu-stage2", stage=2, mix=_STAGE2, steps=6000, warmup_steps=300, peak_lr=2e-4, final_lr=2e-5),
    TrainConfig(name="cpu-stage3", stage=3, mix={"R": 1.0}, steps=4000, warmup_steps=200, peak_lr=1e-4,
                final_lr=1e-5),
    # a short, gentle refinement of a policy that has already trained on the same robot demos (R-only or R + DAgger
    # from the shipped robot-only policy): cpu-stage3's 4000 steps at 1e-4 on top of it over-fit (measured, lock-step
    # open_box, 20 seeds: R alone fell from 7/20 to 4/20), so a quarter of the steps at 3e-5 (the paper's stage 3 also
    # takes a lower rate than its stage 2). The cpu pipeline's stage 3: on the pipeline's stage-2 policy with R + its
    # DAgger recoveries it reached 9/20 (mean 7.3) where cpu-stage3 reached 3/20 (4.8), the same 20 seeds
    TrainConfig(name="cpu-stage3-short", stage=3, mix={"R": 1.0}, steps=1000, warmup_steps=100, peak_lr=3e-5,
                final_lr=3e-6),
    # robot-only from scratch (the ablation's first row): the stage-3 data, a from-scratch schedule
    TrainConfig(name="cpu-robot-only", stage=3, mix={"R": 1.0}, steps=12000, warmup_steps=300, peak_lr=3e-4,
                final_lr=3e-5),
    # co-training from scratch on the robot-only schedule, glove and robot demos 1:1: what G adds at the same robot
    # demos and the same steps, compared step for step with cpu-robot-only (a diagnostic beside the ablation's rows)
    TrainConfig(name="cpu-cotrain-g", stage=2, mix={"G": 1.0, "R": 1.0}, steps=12000, warmup_steps=300, peak_lr=3e-4,
                final_lr=3e-5),
    # the same with raw task ego added, HT : G : R at 1:1:1 (stage 2's composition without the GeoFormer alignment)
    TrainConfig(name="cpu-cotrain-htg", stage=2, mix=_STAGE2, steps=12000, warmup_steps=300, peak_lr=3e-4,
                final_lr=3e-5),
    TrainConfig(name="test-tiny-stage1", stage=1, model="test-tiny", mix={"HB": 1.0}, batch_size=4, steps=4,
                warmup_steps=1, num_workers=0, save_every=2, log_every=1, augment=False),
    TrainConfig(name="test-tiny-stage2", stage=2, model="test-tiny", mix=_STAGE2, batch_size=6, steps=4,
                warmup_steps=1, num_workers=0, save_every=2, log_every=1, augment=False),
    TrainConfig(name="test-tiny-stage3", stage=3, model="test-tiny", mix={"R": 1.0}, batch_size=4, steps=4,
                warmup_steps=1, num_workers=0, save_every=2, log_every=1),
)}


def get_train_config(name: str) -> TrainConfig:
    """A registered training config by name; an unknown name lists the valid ones."""
    try:
        return _CONFIGS[name]
    except KeyError:
        raise KeyError(f"unknown train config {name!r}; valid: {', '.join(sorted(_CONFIGS))}") from None


def train_config_names() -> list[str]:
    return sorted(_CONFIGS)
