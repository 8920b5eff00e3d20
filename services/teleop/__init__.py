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

Operator input (logic transport-free; the two transports are thin adapters):

- ``packet``: ``OperatorPacket`` / ``SidePacket``, one operator sample (pose, tracked, fingers, buttons, seq,
  device stamp, stream, arrival), validated with the field named; ``packet_from_message`` / ``to_message``;
- ``sources``: the ``InputSource`` interface (``poll`` / ``latest`` / ``stats`` / ``close``), ``PacketSink``,
  ``QueuedSource`` (bounded);
- ``zenoh_source``: ``ZenohSource``, ``OperatorInput`` on ``teleop_input(operator)`` (adapter: zenoh);
- ``bridge_protocol`` / ``bridge``: the headset websocket protocol (JSON / msgpack) and ``bridge_router(sink,
  api_key)`` (adapter: FastAPI); README.md documents the protocol;
- ``expert_replay`` / ``synthetic``: ``ExpertTrajectory`` (an expert episode by FK), ``SyntheticOperator`` and
  ``SYNTHETIC_CONFIGS`` ("clean", "realistic", "harsh");
- ``hygiene`` / ``hygiene_config`` / ``gate``: ``InputHygiene`` (stale, reordered, superseded, implausible
  packets rejected and counted) and the ``TrackingGate`` (bridge short gaps, HOLD, RELEASE).

The service (takeover flow, DAgger recording, ``__main__``) is still to come.
"""
