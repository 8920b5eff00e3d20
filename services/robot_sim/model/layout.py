"""Where things are in the world frame (x forward, y left, z up; the table top is z = 0). No mujoco import.

The arm bases (``ARM_BASES``) are part of the robot description: ``robot_model.figures``.
"""

from __future__ import annotations

TABLE_TOP_Z = 0.0
TABLE_CENTER_XY = (0.30, 0.0)
TABLE_HALF = (0.42, 0.6, 0.02)
TOP_CAMERA = {"eye": (0.08, 0.0, 0.95), "target": (0.36, 0.0, 0.0)}
# Wrist camera in the hand frame: behind the back of the hand, looking along the fingers.
# behind and below the palm, looking past the fingers: the palm fills less of the view, the workspace shows
WRIST_CAMERA = {"eye": (-0.10, 0.0, -0.02), "target": (0.10, 0.0, 0.30), "up": (-1.0, 0.0, 0.0)}
HEAD_HOME = {"eye": (-0.12, 0.0, 0.72), "target": (0.38, 0.0, 0.0)}  # where a person's head would be
EGO_FOVY_DEG = 60.0  # head-mounted cameras are wider than the D435 colour camera
