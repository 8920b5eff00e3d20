"""services.inference (see README)."""
