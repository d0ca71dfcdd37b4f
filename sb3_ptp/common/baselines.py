"""The paper's model-free baseline: SB3's own TD3 (or SAC) with its HER buffer (infinite
horizon)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, GymEnv
from stable_baselines3.common.vec_env import VecNormalize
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


class ScaledHerReplayBuffer(HerReplayBuffer):
    """SB3's HerReplayBuffer with every sampled reward, real or relabelled, multiplied by
    ``reward_scale``: the knob TDM has (SPEC.md: 10 for push and reach), so that a tuning
    grid can give the HER baselines the same.

    :param reward_scale: factor applied to the rewards of each sampled minibatch (> 0)
    """

    def __init__(self, *args: Any, reward_scale: float = 1.0, **kwargs: Any) -> None:
        if not (np.isfinite(reward_scale) and reward_scale > 0):
            raise ValueError(f"reward_scale must be a finite number > 0, got {reward_scale}")
        super().__init__(*args, **kwargs)
        self.reward_scale = float(reward_scale)

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        samples = super().sample(batch_size, env)
        if self.reward_scale == 1.0:
            return samples
        return samples._replace(rewards=samples.rewards * self.reward_scale)


def _her_settings(kwargs: dict[str, Any], reward_scale: float) -> dict[str, Any]:
    """:data:`TD3_HER_DEFAULTS` updated by ``kwargs``, with the scaled HER buffer."""
    settings = {**TD3_HER_DEFAULTS, **kwargs}
    buffer_kwargs = {**(settings.get("replay_buffer_kwargs") or {}), "reward_scale": reward_scale}
    return {**settings, "replay_buffer_kwargs": buffer_kwargs}


def make_td3_her(
    env: GymEnv | str, exploration_noise: float = 0.1, reward_scale: float = 1.0, **kwargs: Any
) -> TD3:
    """SB3 TD3 + HER (:class:`ScaledHerReplayBuffer`) on ``env`` with
    :data:`TD3_HER_DEFAULTS` (``kwargs`` override).

    :param env: a goal env
    :param exploration_noise: std of the Gaussian action noise (unless ``action_noise`` given)
    :param reward_scale: factor applied to every reward the critic learns from
    :param kwargs: any other TD3 argument
    """
    settings = _her_settings(kwargs, reward_scale)
    model = TD3("MultiInputPolicy", env, replay_buffer_class=ScaledHerReplayBuffer, **settings)
    if "action_noise" not in kwargs and exploration_noise > 0:
        assert isinstance(model.action_space, spaces.Box)
        n_actions = model.action_space.shape[0]
        model.action_noise = NormalActionNoise(
            np.zeros(n_actions), exploration_noise * np.ones(n_actions)
        )
    return model


def make_sac_her(env: GymEnv | str, reward_scale: float = 1.0, **kwargs: Any) -> SAC:
    """SB3 SAC + HER (:class:`ScaledHerReplayBuffer`) on ``env`` with
    :data:`TD3_HER_DEFAULTS` (``kwargs`` override); SAC explores through its own entropy
    term, so no action noise is added.

    :param env: a goal env
    :param reward_scale: factor applied to every reward the critic learns from
    :param kwargs: any other SAC argument
    """
    settings = _her_settings(kwargs, reward_scale)
    return SAC("MultiInputPolicy", env, replay_buffer_class=ScaledHerReplayBuffer, **settings)
