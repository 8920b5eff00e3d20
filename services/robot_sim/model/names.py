"""Naming scheme of the MuJoCo model (one place, used by the builder, the backend, the tasks and the tests)."""

from __future__ import annotations

from robot_model.figures import HAND_CHANNEL_JOINTS, PIPER, REVO2
from shared import action_layout as al

CAMERAS = ("top", "wrist_left", "wrist_right")
EGO_CAMERA = "ego"
ROBOT_GEOM_GROUP = 2  # contype bit of every robot geom (arms and hands)
ENV_CONTYPE = 1


def arm_joint(side: str, j: str) -> str:
    return f"{side}_{j}"


def hand_joint(side: str, j: str) -> str:
    return f"{side}_hand_{j}"


def link_body(side: str, i: int) -> str:
    return f"{side}_link{i}"


def hand_body(side: str, j: str = "base") -> str:
    return f"{side}_hand_{j}"


def palm_site(side: str) -> str:
    return f"{side}_palm"


def tip_site(side: str, finger: str) -> str:
    return f"{side}_{finger}_tip"


def actuated_joints() -> tuple[str, ...]:
    """MuJoCo joint of each of the 24 command channels, in the shared action layout order."""
    out = []
    for g in al.GROUPS:
        if g.kind == "arm":
            out += [arm_joint(g.side, j.name) for j in PIPER]
        else:
            out += [hand_joint(g.side, j) for j in HAND_CHANNEL_JOINTS]
    return tuple(out)


def mimic_joints(side: str) -> tuple[tuple[str, str, float], ...]:
    """(follower, leader, multiplier) MuJoCo joint names of one hand."""
    return tuple((hand_joint(side, j.name), hand_joint(side, j.mimic[0]), j.mimic[1]) for j in REVO2[side] if j.mimic)
