"""The shared robot-native action space A_t (paper eq. (6), Sec. III-B), defined once.

A_t = [left_arm(6), left_hand(6), right_arm(6), right_hand(6)] in R^24.

Arm values are joint angles in rad, limits from the AgileX Piper description (joint1..joint6).
Hand values are normalised motor commands in [0, 1] (0 = open, 1 = closed) for the six driven channels of a
Revo2 hand: thumb metacarpal (rotation), thumb proximal (flex), index, middle, ring, pinky.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CONTROL_HZ = 30.0
CONTROL_DT = 1.0 / CONTROL_HZ
HORIZON = 50
D_ARM = 6
D_HAND = 6
SIDES = ("left", "right")
ACTION_DIM = 2 * (D_ARM + D_HAND)

ARM_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
HAND_CHANNELS = ("thumb_rotation", "thumb_flex", "index", "middle", "ring", "pinky")

# Piper joint limits [rad] (reference figures: joint1..joint6 lower/upper).
ARM_LOWER = (-2.618, 0.0, -2.967, -1.832, -1.22, -3.14)
ARM_UPPER = (2.618, 3.14, 0.0, 1.832, 1.22, 3.14)
# Rate limits used by the safety layer by default: Piper joints ~pi rad/s; a hand closes fully in 0.5 s.
ARM_MAX_RATE = 3.14  # rad/s
HAND_MAX_RATE = 2.0  # 1/s (normalised units)
# Revo2 joint ranges that a normalised hand command maps onto [rad]; the distal joints mimic these.
HAND_JOINT_UPPER = (1.57, 1.03, 1.41, 1.41, 1.41, 1.41)


@dataclass(frozen=True)
class Group:
    """One contiguous block of the action vector."""

    name: str  # e.g. "left_arm"
    side: str
    kind: str  # "arm" | "hand"
    slice: slice
    unit: str


def _groups() -> tuple[Group, ...]:
    out, start = [], 0
    for side in SIDES:
        for kind, n, unit in (("arm", D_ARM, "rad"), ("hand", D_HAND, "normalised [0,1]")):
            out.append(Group(f"{side}_{kind}", side, kind, slice(start, start + n), unit))
            start += n
    return tuple(out)


GROUPS = _groups()
GROUP = {g.name: g for g in GROUPS}
LEFT_ARM = GROUP["left_arm"].slice
LEFT_HAND = GROUP["left_hand"].slice
RIGHT_ARM = GROUP["right_arm"].slice
RIGHT_HAND = GROUP["right_hand"].slice

NAMES: tuple[str, ...] = tuple(
    f"{g.side}_{j}" if g.kind == "arm" else f"{g.side}_hand_{j}"
    for g in GROUPS
    for j in (ARM_JOINTS if g.kind == "arm" else HAND_CHANNELS)
)
UNITS: tuple[str, ...] = tuple(g.unit for g in GROUPS for _ in range(g.slice.stop - g.slice.start))

LOWER = np.array([v for g in GROUPS for v in (ARM_LOWER if g.kind == "arm" else (0.0,) * D_HAND)], np.float64)
UPPER = np.array([v for g in GROUPS for v in (ARM_UPPER if g.kind == "arm" else (1.0,) * D_HAND)], np.float64)
MAX_RATE = np.array(
    [ARM_MAX_RATE if g.kind == "arm" else HAND_MAX_RATE for g in GROUPS for _ in range(g.slice.stop - g.slice.start)],
    np.float64,
)
LOWER.setflags(write=False)
UPPER.setflags(write=False)
MAX_RATE.setflags(write=False)

# A neutral, within-limits configuration: arms at a folded rest pose, hands open.
_ARM_REST = (0.0, 0.2, -0.2, 0.0, 0.0, 0.0)
REST = np.array([v for g in GROUPS for v in (_ARM_REST if g.kind == "arm" else (0.0,) * D_HAND)], np.float64)
REST.setflags(write=False)


def index(name: str) -> int:
    """Index of one named channel, e.g. ``index("right_joint3")``; unknown names list the valid ones."""
    try:
        return NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown action channel {name!r}; valid: {', '.join(NAMES)}") from None


def split(a: np.ndarray) -> dict[str, np.ndarray]:
    """Views of the four blocks of an action (..., 24) array."""
    a = np.asarray(a)
    if a.shape[-1] != ACTION_DIM:
        raise ValueError(f"action last dim must be {ACTION_DIM}, got shape {a.shape}")
    return {g.name: a[..., g.slice] for g in GROUPS}


def join(left_arm, left_hand, right_arm, right_hand) -> np.ndarray:
    """Concatenate the four blocks (each (..., 6)) into (..., 24) in the canonical order."""
    return np.concatenate([np.asarray(x, np.float64) for x in (left_arm, left_hand, right_arm, right_hand)], axis=-1)


def clip(a: np.ndarray) -> np.ndarray:
    """Clip an action (..., 24) to the joint/hand limits."""
    return np.clip(a, LOWER, UPPER)


def within_limits(a: np.ndarray, tol: float = 1e-9) -> bool:
    a = np.asarray(a)
    return bool(np.all(a >= LOWER - tol) and np.all(a <= UPPER + tol))


def normalize_actions(a, mean, std):
    """Paper eq. (23), Appendix A: Â = (A − μ) ⊘ σ, per channel (element-wise; numpy arrays or torch tensors that
    broadcast over the last axis). The policy normalises its state input q the same way; the action-distribution
    metrics standardise with statistics pooled over the sources they compare."""
    return (a - mean) / std


def denormalize_actions(a_hat, mean, std):
    """The inverse of paper eq. (23), Appendix A: A = Â ⊙ σ + μ (policy outputs back to robot units)."""
    return a_hat * std + mean
