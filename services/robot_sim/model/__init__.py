"""The project's own MJCF (built with ``mujoco.MjSpec``) of two Piper arms with Revo2 hands, from the figures.

The kinematic tables live in ``robot_model.figures`` (shared with the Pinocchio model and teleop); ``names`` holds
the naming scheme; ``scene.build_model(config, task)`` builds the MuJoCo model.
"""
