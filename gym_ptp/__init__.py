"""Gymnasium goal environments from "Planning with Goal-Conditioned Policies".

Importing the package registers every ``ptp/...`` id (see ``gym_ptp.registration``).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from gym_ptp.registration import ENV_SPECS, register_envs  # noqa: E402

register_envs()

__all__ = ["ENV_SPECS", "register_envs"]
__version__ = "0.1.0"
