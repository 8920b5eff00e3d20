#!/usr/bin/env bash
# Create (or reuse) the project venv in .venv and install the project with the given extras.
# Usage: scripts/bootstrap.sh [extras]      (default extras: all,test)
# Re-installs only when pyproject.toml or the extras changed. Python >= 3.11 is required.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-all,test}"
venv="${EW2D_VENV:-.venv}"

pick_python() {
  for py in "${PYTHON:-}" python3.11 python3.12 python3.13 python3; do
    [ -n "$py" ] || continue
    if command -v "$py" >/dev/null 2>&1 && "$py" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
      echo "$py"; return 0
    fi
  done
  echo "error: Python >= 3.11 not found (set PYTHON=/path/to/python3.11)" >&2; return 1
}

if [ ! -x "$venv/bin/python" ]; then
  py=$(pick_python)
  echo "[bootstrap] creating $venv with $($py --version)"
  "$py" -m venv "$venv"
fi
stamp="$venv/.ew2d-installed"
want="$(cat pyproject.toml scripts/bootstrap.sh | sha256sum | cut -d' ' -f1) $extras"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[bootstrap] installing .[$extras] into $venv (first run takes a few minutes)"
  log=$(mktemp)
  # torch is pinned (==2.13.0) in pyproject; pip takes the CPU wheel when one is available locally.
  if ! { "$venv/bin/python" -m pip install -q --upgrade pip && "$venv/bin/python" -m pip install -q -e ".[$extras]"; } >"$log" 2>&1; then
    grep -v "is ignored" "$log" >&2; echo "[bootstrap] pip install failed" >&2; exit 1
  fi
  # openpi-client (for the websocket interop tests) pins numpy<2 in its metadata but runs on numpy 2: no deps.
  if [[ ",$extras," == *",test,"* ]] && ! "$venv/bin/python" -m pip install -q --no-deps openpi-client==0.1.2 >"$log" 2>&1; then
    grep -v "is ignored" "$log" >&2; echo "[bootstrap] pip install openpi-client failed" >&2; exit 1
  fi
  rm -f "$log"
  "$venv/bin/python" -c "import shared, zenoh, msgpack, pydantic, cv2, pyarrow" \
    || { echo "[bootstrap] install failed" >&2; exit 1; }
  echo "$want" > "$stamp"
fi
