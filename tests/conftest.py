"""Shared test setup: headless rendering and the registered env ids."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gym_ptp  # noqa: E402,F401  (registers the ids)

ALL_IDS = sorted(gym_ptp.ENV_SPECS)
POINTMASS_IDS = [env_id for env_id in ALL_IDS if env_id.startswith("ptp/Pointmass")]
