"""The EgoWild2Dex services: robot_sim, inference, alignment, teleop (each `python -m services.<name>`)."""
