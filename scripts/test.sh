#!/usr/bin/env bash
# The test suite (fast tests; add `-m slow` for the long ones): see README.md.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup_env.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/python -m ruff check gym_ptp sb3_ptp tests benchmarks examples
.venv/bin/python -m ruff format --check gym_ptp sb3_ptp tests benchmarks examples
# the documentation site, warnings as errors (a broken reference or docstring fails)
.venv/bin/python -m sphinx -W --keep-going -q -b html docs docs/_build/html
exec .venv/bin/python -m pytest -q "$@"
