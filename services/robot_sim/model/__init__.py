"""The project's own MJCF (built with ``mujoco.MjSpec``) of two Piper arms with Revo2 hands, from the figures.

``figures`` holds the kinematic tables, ``names`` the naming scheme; ``scene.build_model(config, task)`` builds
the MuJoCo model (imports mujoco lazily so that ``figures``/``names`` stay cheap).
"""
