"""The project's one contract: action layout, messages, codec, key expressions, bus helpers, HAL, episode storage.

Imports no torch, mujoco or fastapi.
"""
