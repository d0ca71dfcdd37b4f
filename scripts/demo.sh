#!/usr/bin/env bash
# The main job on a small default: see README.md.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup_env.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
exec .venv/bin/python examples/main_job.py "$@"
