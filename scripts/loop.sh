#!/usr/bin/env bash
# The main job: the full local loop (embedded zenoh router + every service, supervised), no docker needed.
# With no arguments it runs 3 seeded episodes of the served policy, one scripted takeover (when an expert store is
# given: --expert-store DIR or EW2D_TELEOP_EXPERT_STORE), and writes the run report to runs/loop_report/report.md.
# Arguments go to the launcher (see: scripts/loop.sh --help); the report is written at the end of every run
# (--report DIR elsewhere, --report '' for none); --episodes 3 is added only when none of --episodes, --duration
# or --until-chunks is given.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh all
export MUJOCO_GL="${MUJOCO_GL:-egl}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
defaults=(--report runs/loop_report)
case " $* " in
  *" --episodes"*|*" --duration"*|*" --until-chunks"*|*" -h "*|*" --help "*) ;;
  *) defaults+=(--episodes 3) ;;
esac
exec .venv/bin/python -m services.launcher "${defaults[@]}" "$@"
