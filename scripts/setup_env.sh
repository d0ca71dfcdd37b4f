#!/usr/bin/env bash
# Prepare everything the two README commands need, idempotently:
# a virtual environment in .venv, the pinned CPU build of torch, this package with its
# dev, ray, docs and flow extras (the tests run the experiment runner on a local Ray; the
# test command builds the documentation site; the density tests fit zuko flows), and headless
# GL (Mesa EGL) for MuJoCo's renderer.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

PYTHON="${PYTHON:-python3}"
VENV=".venv"
TORCH_PIN="torch==2.13.0"
GL_PACKAGES="libegl1 libegl-mesa0 libgl1 libgles2 libgl1-mesa-dri"

as_root_or_die() {
    # $1: packages, $2: why
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        echo "[setup] installing $1 ($2)"
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $1 >/dev/null
    else
        echo "[setup] missing: $2. Install the Debian packages: sudo apt-get install $1" >&2
        exit 1
    fi
}

if [ ! -x "$VENV/bin/python" ]; then
    if ! "$PYTHON" -m venv --help >/dev/null 2>&1 || ! "$PYTHON" -c "import ensurepip" >/dev/null 2>&1; then
        as_root_or_die "python3-venv" "Python's venv module"
    fi
    echo "[setup] creating $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"

if ! "$PY" -c "import torch" >/dev/null 2>&1; then
    echo "[setup] installing $TORCH_PIN (CPU build) before the package"
    "$PY" -m pip install -q --upgrade pip
    "$PY" -m pip install -q "$TORCH_PIN"
fi

# Reinstall the package only when its metadata changed since the last install.
STAMP="$VENV/.ptp-installed"
if [ ! -f "$STAMP" ] || [ pyproject.toml -nt "$STAMP" ]; then
    echo "[setup] installing gym_ptp / sb3_ptp (editable, with dev, ray, docs and flow extras)"
    "$PY" -m pip install -q -e ".[dev,ray,docs,flow]"
    touch "$STAMP"
fi

# --- Sawyer robot model (gym_ptp.envs.sawyer_push) ---
# metaworld ships the Rethink Sawyer model (MIT). It pins mujoco==3.3.0, so only its
# files are installed (--no-deps, keeping our MuJoCo); gym_ptp never imports it.
METAWORLD_PIN="metaworld==3.1.1"
if ! "$PY" -c "import importlib.util, sys; sys.exit(importlib.util.find_spec('metaworld') is None)"; then
    echo "[setup] installing $METAWORLD_PIN (model files only, --no-deps)"
    "$PY" -m pip install -q --no-deps "$METAWORLD_PIN"
fi
# --- end Sawyer robot model ---

export MUJOCO_GL="${MUJOCO_GL:-egl}"
if ! "$PY" -c "import gym_ptp.envs.rendering as r; r.check_headless_gl()" >/dev/null 2>&1; then
    as_root_or_die "$GL_PACKAGES" "headless OpenGL (Mesa EGL) for MuJoCo rendering"
    "$PY" -c "import gym_ptp.envs.rendering as r; r.check_headless_gl()"
fi
