"""services.teleop: operator input -> robot-native commands (see README and issue 9).

The retargeting library, logic only (no zenoh, no fastapi, no mujoco; training imports it to convert human
demonstrations into the shared action space, so there is one implementation):

- ``poses``: ``SideInput`` (one side of an operator sample), ``side_inputs(OperatorInput)``, rotation helpers;
- ``calibration``: ``calibrate_pivot`` / ``corrected_wrist``, controller-pivot calibration, paper eq. (21);
- ``filters``: ``ema``, ``slerp``, ``limit_translation``, ``limit_rotation``, ``PoseFilter``, paper eq. (22);
- ``relpose``: ``rel_pose``, RelPose retargeting, paper eq. (7);
- ``ik``: ``DualArmIK``, H_arm := IK(X*), paper eq. (8), on ``robot_model`` (rate limits, residual hold);
- ``hand``: ``hand_retarget`` / ``HandCalibration``, H_hand, paper eq. (8);
- ``anchored``: ``anchored_delta_cmd`` / ``Anchor``, Anchored Delta-Cmd, paper eq. (20);
- ``retarget``: ``Retargeter``, the pipeline composing them into A_t (paper eq. (6)).

The service (input sources, input hygiene, takeover flow, DAgger recording, ``__main__``) is still to come.
"""
