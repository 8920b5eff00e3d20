"""services.alignment (see README)."""
