"""Kinematic figures of the Piper arm and the Revo2 hand (joint origins, axes, limits, masses, mimic ratios), and
how the project assembles them (hand on the flange, palm point, where the two arms stand).

The part figures are facts taken from the manufacturers' public descriptions (AgileX Piper, BrainCo Revo2); the
project authors its own model from them with primitive geometry. Both the MuJoCo builder
(``services/robot_sim/model/``) and the Pinocchio model (``robot_model/kinematics.py``) are built from these tables,
and a test checks that their forward kinematics agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class JointFig:
    name: str
    parent: str  # parent body/link name ("base" = the arm base or the hand base)
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]  # URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)
    axis: tuple[float, float, float]
    lower: float
    upper: float
    mass: float  # mass of the child link [kg]
    mimic: tuple[str, float] | None = None  # (leader joint, multiplier)


# ---- Piper arm: joint1..joint6, child links link1..link6 (link6 is the flange).
PIPER: tuple[JointFig, ...] = (
    JointFig("joint1", "base", (0, 0, 0.123), (0, 0, -1.5708), (0, 0, 1), -2.618, 2.618, 0.098),
    JointFig("joint2", "link1", (0, 0, 0), (1.5708, -0.10095, -1.5708), (0, 0, 1), 0.0, 3.14, 0.290),
    JointFig("joint3", "link2", (0.28503, 0, 0), (0, 0, 1.3826), (0, 0, 1), -2.967, 0.0, 0.291),
    JointFig("joint4", "link3", (0.021984, 0.25075, 0), (-1.5708, 0, 0), (0, 0, -1), -1.832, 1.832, 0.127),
    JointFig("joint5", "link4", (0, 0, 0), (1.5708, -0.087266, 0), (0, 0, 1), -1.22, 1.22, 0.145),
    JointFig("joint6", "link5", (0, 0.091, 0.0014165), (-1.5708, -1.5708, 0), (0, 0, -1), -3.14, 3.14, 0.150),
)
# Centre of mass of each link in its own frame [m] (rounded from the description), used for the inertials.
PIPER_COM = {
    "link1": (0.0013, 0.0003, -0.0092), "link2": (0.1476, -0.0174, 0.0018), "link3": (0.0157, 0.1045, 0.0005),
    "link4": (0.0003, -0.0010, -0.0047), "link5": (0.0001, 0.0567, -0.0020), "link6": (0.0, 0.0003, 0.0342),
}
# Principal moments [kg m^2] (diagonal of the description's inertia tensors, rounded).
PIPER_INERTIA = {
    "link1": (7.8e-5, 9.2e-5, 8.2e-5), "link2": (1.5e-4, 1.73e-3, 1.77e-3), "link3": (2.2e-4, 1.0e-4, 2.4e-4),
    "link4": (3.8e-5, 4.9e-5, 4.1e-5), "link5": (4.4e-5, 5.6e-5, 4.9e-5), "link6": (4.3e-5, 1.0e-4, 1.18e-4),
}

# ---- Revo2 hand. 6 driven channels (order = shared.action_layout.HAND_CHANNELS) and 5 mimic followers.
HAND_BASE_MASS = 0.238
HAND_CHANNEL_JOINTS = ("thumb_metacarpal", "thumb_proximal", "index_proximal", "middle_proximal",
                       "ring_proximal", "pinky_proximal")
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
_SEG = 0.009  # mass of each finger segment [kg]

REVO2_LEFT: tuple[JointFig, ...] = (
    JointFig("thumb_metacarpal", "base", (0.0045, -0.019, 0.027825), (0, 0, 0.16787), (0, 0, 1), 0, 1.57, 0.01),
    JointFig("thumb_proximal", "thumb_metacarpal", (0, -0.014227, 0), (-0.17488, 0.23736, -0.16787), (-1, 0, 0),
             0, 1.03, 0.05),
    JointFig("thumb_distal", "thumb_proximal", (0, -0.052, 0), (0, 0, 0), (-1, 0, 0), 0, 1.03, 0.01,
             ("thumb_proximal", 1.0)),
    JointFig("index_proximal", "base", (-0.0021349, -0.029578, 0.080876), (0.11819, 0.14743, 0.17422), (0, 1, 0),
             0, 1.41, _SEG),
    JointFig("index_distal", "index_proximal", (0, 0, 0.032), (0, 0, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("index_proximal", 1.155)),
    JointFig("middle_proximal", "base", (-0.0045935, -0.010061, 0.084993), (0.039468, 0.1483, 0.057975),
             (0, 1, 0), 0, 1.41, _SEG),
    JointFig("middle_distal", "middle_proximal", (0, 0, 0.037), (0, 0.12654, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("middle_proximal", 1.155)),
    JointFig("ring_proximal", "base", (-0.0046877, 0.010026, 0.083982), (-0.039462, 0.14721, -0.057932),
             (0, 1, 0), 0, 1.41, _SEG),
    JointFig("ring_distal", "ring_proximal", (0, 0, 0.035), (0, 0.12654, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("ring_proximal", 1.155)),
    JointFig("pinky_proximal", "base", (-0.0023733, 0.029356, 0.078694), (-0.11815, 0.14491, -0.17392),
             (0, 1, 0), 0, 1.41, _SEG),
    JointFig("pinky_distal", "pinky_proximal", (0, 0, 0.029), (0, 0, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("pinky_proximal", 1.155)),
)
REVO2_RIGHT: tuple[JointFig, ...] = (
    JointFig("thumb_metacarpal", "base", (0.005619, 0.019867, 0.027825), (0, 0, -0.16787), (0, 0, -1), 0, 1.57,
             0.01),
    JointFig("thumb_proximal", "thumb_metacarpal", (0, 0.014227, 0), (0.17488, 0.23736, 0.16787), (1, 0, 0),
             0, 1.03, 0.05),
    JointFig("thumb_distal", "thumb_proximal", (0, 0.052, 0), (0, 0, 0), (1, 0, 0), 0, 1.03, 0.01,
             ("thumb_proximal", 1.0)),
    JointFig("index_proximal", "base", (-0.0021181, 0.029568, 0.080876), (-0.11819, 0.14743, -0.17422), (0, 1, 0),
             0, 1.41, _SEG),
    JointFig("index_distal", "index_proximal", (0, 0, 0.032), (0, 0, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("index_proximal", 1.155)),
    JointFig("middle_proximal", "base", (-0.0045767, 0.010051, 0.084993), (-0.039468, 0.1483, -0.057975),
             (0, 1, 0), 0, 1.41, _SEG),
    JointFig("middle_distal", "middle_proximal", (0, 0, 0.037), (0, 0, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("middle_proximal", 1.155)),
    JointFig("ring_proximal", "base", (-0.0046709, -0.010037, 0.083982), (0.039462, 0.14721, 0.057932),
             (0, 1, 0), 0, 1.41, _SEG),
    JointFig("ring_distal", "ring_proximal", (0, 0, 0.035), (0, 0, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("ring_proximal", 1.155)),
    JointFig("pinky_proximal", "base", (-0.0023566, -0.029366, 0.078694), (0.11815, 0.14491, 0.17392),
             (0, 1, 0), 0, 1.41, _SEG),
    JointFig("pinky_distal", "pinky_proximal", (0, 0, 0.029), (0, 0, 0), (0, 1, 0), 0, 1.63, _SEG,
             ("pinky_proximal", 1.155)),
)
REVO2 = {"left": REVO2_LEFT, "right": REVO2_RIGHT}
# Fingertip point in the distal link frame [m] (the description's fixed "tip" links).
TIP = {
    "left": {"thumb": (0, -0.026529, -0.0017734), "index": (0.011097, 0, 0.035739),
             "middle": (0.0073534, 0, 0.041703), "ring": (0.0071824, 0, 0.040734), "pinky": (0.010221, 0, 0.032918)},
    "right": {"thumb": (0, 0.026529, -0.0017734), "index": (0.011097, 0, 0.035739),
              "middle": (0.012558, 0, 0.040442), "ring": (0.012266, 0, 0.039501), "pinky": (0.010221, 0, 0.032918)},
}

# ---- Assembly (the project's choices, shared by the MuJoCo scene, the Pinocchio model and teleop).
# Where the hand base sits on the flange (link6) and how it is turned about the flange axis.
MOUNT_POS = (0.0, 0.0, 0.015)
MOUNT_RPY = (0.0, 0.0, -math.pi / 2)
PALM_SITE_POS = (0.035, 0.0, 0.065)  # the grasp point in front of the palm, hand frame [m]
# Piper bases on the table in the world frame (x forward, y left, z up; table top z = 0), facing +x.
ARM_BASES = {"left": (0.0, 0.27, 0.0), "right": (0.0, -0.27, 0.0)}
