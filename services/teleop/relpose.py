"""RelPose retargeting, paper eq. (7), Appendix A:  X*_t = RelPose(X^src_t; X^src_t0, X^ee_t0).

The paper fixes what RelPose maps (the operator's motion since the calibration pose t0 onto the robot's
end-effector pose at t0) but not the formula. This module uses the motion expressed in the world:

    p*_t = p^ee_t0 + s R_a (p^src_t - p^src_t0)
    R*_t = R_a (R^src_t (R^src_t0)^T) R_a^T R^ee_t0

with R_a the fixed rotation from the operator's tracking frame to the robot's world frame (identity when the
tracking frame is set up aligned with the robot, e.g. a yaw when the operator faces the robot) and s a motion
scale (1 by default). Why this form rather than the body-frame X^ee_t0 (X^src_t0)^-1 X^src_t:

- moving the hand to the left moves the end effector to the left whatever the wrist's orientation;
- it does not depend on how the controller is held relative to the robot's palm: a constant offset C on the
  source, X^src C, cancels in R^src_t (R^src_t0)^T, so no hand-to-palm calibration is needed;
- at t = t0 it returns X^ee_t0 exactly (p) and up to rounding (R), so the command starts where the robot is.

The same rule, anchored at takeover, is the arm part of Anchored Delta-Cmd (paper eq. (20); ``anchored.py``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def rel_pose(x_src: pin.SE3, x_src0: pin.SE3, x_ee0: pin.SE3, frame: np.ndarray | None = None,
             scale: float = 1.0) -> pin.SE3:
    """Target end-effector pose X*_t, paper eq. (7), Appendix A (see the module docstring for the form);
    ``frame`` is R_a (None: identity)."""
    dp = x_src.translation - x_src0.translation
    dr = x_src.rotation @ x_src0.rotation.T
    if frame is not None:
        dp, dr = frame @ dp, frame @ dr @ frame.T
    return pin.SE3(dr @ x_ee0.rotation, x_ee0.translation + scale * dp)
