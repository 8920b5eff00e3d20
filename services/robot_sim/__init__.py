"""services.robot_sim (see README)."""
