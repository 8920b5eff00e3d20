"""services.teleop (see README)."""
