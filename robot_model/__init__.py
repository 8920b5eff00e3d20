"""The robot description shared by robot_sim, teleop and training: two AgileX Piper arms with BrainCo Revo2 hands.

- ``robot_model.figures``: the kinematic tables (joints, limits, masses, mimic ratios) and the assembly (hand mount,
  palm point, arm bases);
- ``robot_model.kinematics``: the Pinocchio model of one arm + hand built from them, forward kinematics and IK.

Imports numpy, pinocchio and ``shared`` only: never mujoco, torch or a service (``tests/robot_model``).
"""
