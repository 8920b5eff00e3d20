#!/usr/bin/env bash
# The test command: sets up .venv (scripts/bootstrap.sh) and runs the whole suite with pytest.
# Extra arguments go to pytest (e.g. scripts/test.sh tests/shared -k codec).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh all,test
export MUJOCO_GL="${MUJOCO_GL:-egl}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
set +e
.venv/bin/python -m pytest --durations=15 "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "error: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
