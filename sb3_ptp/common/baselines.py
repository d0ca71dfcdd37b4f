"""The paper's model-free baseline: SB3's own TD3 (or SAC) with its HER buffer (infinite
horizon)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.her import HerReplayBuffer

#: TD3+HER settings matched to TDM's defaults (networks, batch, learning rate, one
#: update per env step, Gaussian exploration 0.1); ``gamma`` < 1 since it has no horizon.
TD3_HER_DEFAULTS: dict[str, Any] = dict(
    learning_rate=1e-3,
    buffer_size=1_000_000,
    learning_starts=1000,
    batch_size=128,
    gamma=0.99,
    train_freq=1,
    gradient_steps=-1,
    replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
    policy_kwargs=dict(net_arch=[400, 300]),
    device="cpu",
)


def make_td3_her(env: GymEnv | str, exploration_noise: float = 0.1, **kwargs: Any) -> TD3:
    """SB3 TD3 + HerReplayBuffer on ``env`` with :data:`TD3_HER_DEFAULTS` (``kwargs`` override).

    :param env: a goal env
    :param exploration_noise: std of the Gaussian action noise (unless ``action_noise`` given)
    :param kwargs: any other TD3 argument
    """
    settings = {**TD3_HER_DEFAULTS, **kwargs}
    model = TD3("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, **settings)
    if "action_noise" not in kwargs and exploration_noise > 0:
        assert isinstance(model.action_space, spaces.Box)
        n_actions = model.action_space.shape[0]
        model.action_noise = NormalActionNoise(
            np.zeros(n_actions), exploration_noise * np.ones(n_actions)
        )
    return model


def make_sac_her(env: GymEnv | str, **kwargs: Any) -> SAC:
    """SB3 SAC + HerReplayBuffer on ``env`` with :data:`TD3_HER_DEFAULTS` (``kwargs``
    override); SAC explores through its own entropy term, so no action noise is added.

    :param env: a goal env
    :param kwargs: any other SAC argument
    """
    settings = {**TD3_HER_DEFAULTS, **kwargs}
    return SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, **settings)
