"""The learning-rate schedule of every stage (paper Appendix "Policy Training Hyperparameters": cosine decay with
warmup, peak and final learning rates, decay steps)."""

from __future__ import annotations

import math


def cosine_with_warmup(step: int, warmup_steps: int, peak_lr: float, final_lr: float, decay_steps: int) -> float:
    """Learning rate at optimizer step ``step`` (0-based).

    Warmup: linear from peak/(warmup+1) at step 0 to the peak at step ``warmup_steps``;
    decay:  final + (peak - final) * (1 + cos(pi * s)) / 2 with s = (step - warmup) / (decay_steps - warmup);
    after ``decay_steps``: the final learning rate.
    """
    if step < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    if decay_steps <= warmup_steps:
        raise ValueError(f"decay_steps ({decay_steps}) must exceed warmup_steps ({warmup_steps})")
    if step < warmup_steps:
        return peak_lr * (step + 1) / (warmup_steps + 1)
    s = min(1.0, (step - warmup_steps) / (decay_steps - warmup_steps))
    return final_lr + (peak_lr - final_lr) * 0.5 * (1.0 + math.cos(math.pi * s))
