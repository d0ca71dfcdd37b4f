"""Every gym_ptp environment id, registered in one place (called on ``import gym_ptp``)."""

from __future__ import annotations

import gymnasium as gym

EPISODE_STEPS = 100

# id -> (entry point, constructor kwargs). Each suite has a training and a test variant.
ENV_SPECS: dict[str, tuple[str, dict]] = {
    # Pointmass in a U-shaped wall (paper A.1).
    "ptp/PointmassUWall-v0": ("gym_ptp.envs.pointmass:PointmassUWallEnv", {"task": "train"}),
    "ptp/PointmassUWall-Test-v0": ("gym_ptp.envs.pointmass:PointmassUWallEnv", {"task": "test"}),
    # A family of long-horizon tasks: random pairs with a shortest path of at least 8.
    "ptp/PointmassUWall-Long-v0": ("gym_ptp.envs.pointmass:PointmassUWallEnv", {"task": "long"}),
    "ptp/PointmassUWall-Image-v0": (
        "gym_ptp.envs.pointmass:PointmassUWallImageEnv",
        {"task": "train"},
    ),
    "ptp/PointmassUWall-Image-Test-v0": (
        "gym_ptp.envs.pointmass:PointmassUWallImageEnv",
        {"task": "test"},
    ),
    "ptp/PointmassUWall-Image-Long-v0": (
        "gym_ptp.envs.pointmass:PointmassUWallImageEnv",
        {"task": "long"},
    ),
    # --- Sawyer push and reach (paper A.2): entries below this line. ---
    "ptp/SawyerPushAndReach-v0": (
        "gym_ptp.envs.sawyer_push:SawyerPushAndReachEnv",
        {"task": "train"},
    ),
    "ptp/SawyerPushAndReach-Test-v0": (
        "gym_ptp.envs.sawyer_push:SawyerPushAndReachEnv",
        {"task": "test"},
    ),
    "ptp/SawyerPushAndReach-Image-v0": (
        "gym_ptp.envs.sawyer_push:SawyerPushAndReachImageEnv",
        {"task": "train"},
    ),
    "ptp/SawyerPushAndReach-Image-Test-v0": (
        "gym_ptp.envs.sawyer_push:SawyerPushAndReachImageEnv",
        {"task": "test"},
    ),
}


def register_envs() -> None:
    """Register every id of ``ENV_SPECS`` with Gymnasium (idempotent)."""
    for env_id, (entry_point, kwargs) in ENV_SPECS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=entry_point,
            kwargs=kwargs,
            max_episode_steps=EPISODE_STEPS,
        )
