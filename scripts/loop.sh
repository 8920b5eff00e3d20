#!/usr/bin/env bash
# The main job: the full local loop (embedded zenoh router + every service), no docker needed.
# Extra arguments go to the launcher (see: scripts/loop.sh --help).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh all
export MUJOCO_GL="${MUJOCO_GL:-egl}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
exec .venv/bin/python -m services.launcher "$@"
