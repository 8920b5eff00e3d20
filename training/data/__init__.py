"""Sim data for the four sources (HB, HT, G, R), curation, dataset tools (loaders, statistics, LeRobot export)."""
