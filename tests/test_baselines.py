"""The HER baselines' reward scale: every sampled reward scaled, kept through save/load,
divided out of the planner's step counts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import TD3
from stable_baselines3.common.env_util import make_vec_env

import gym_ptp  # noqa: F401  (registers the ids)
from sb3_ptp.common.baselines import ScaledHerReplayBuffer, make_sac_her, make_td3_her
from sb3_ptp.planning import HerValue
from sb3_ptp.planning.values import sparse_reward_steps

ENV_ID = "ptp/PointmassUWall-v0"
SMALL = dict(net_arch=[16])


def _filled(reward_scale: float, reward_type: str = "dense") -> TD3:
    env = make_vec_env(ENV_ID, n_envs=1, seed=0, env_kwargs=dict(reward_type=reward_type))
    model = make_td3_her(
        env,
        reward_scale=reward_scale,
        policy_kwargs=SMALL,
        buffer_size=1000,
        learning_starts=1000,
        seed=0,
    )
    model.learn(300)  # rollouts only: learning starts after the budget
    return model


def test_every_sampled_reward_real_and_relabelled_is_scaled() -> None:
    model = _filled(10.0)
    buffer = model.replay_buffer
    assert isinstance(buffer, ScaledHerReplayBuffer) and buffer.reward_scale == 10.0
    np.random.seed(3)
    scaled = buffer.sample(256)
    buffer.reward_scale = 1.0
    np.random.seed(3)
    plain = buffer.sample(256)
    for key in plain.observations:
        np.testing.assert_array_equal(scaled.observations[key], plain.observations[key])
    np.testing.assert_allclose(scaled.rewards.numpy(), 10.0 * plain.rewards.numpy(), rtol=1e-6)
    # The unscaled rewards are the env's own: -distance of the (relabelled) goals.
    env = model.get_env().envs[0].unwrapped
    expected = env.compute_reward(
        plain.next_observations["achieved_goal"].numpy(),
        plain.observations["desired_goal"].numpy(),
        [{}] * 256,
    )
    np.testing.assert_allclose(plain.rewards.numpy().ravel(), expected, rtol=1e-5, atol=1e-6)
    assert (plain.rewards < 0).any()


def test_the_reward_scale_survives_save_and_load(tmp_path) -> None:
    model = _filled(10.0)
    model.save(tmp_path / "td3")
    loaded = TD3.load(tmp_path / "td3", env=make_vec_env(ENV_ID, n_envs=1))
    assert isinstance(loaded.replay_buffer, ScaledHerReplayBuffer)
    assert loaded.replay_buffer.reward_scale == 10.0
    assert loaded.replay_buffer_kwargs["reward_scale"] == 10.0
    # replay_buffer_kwargs=None, as SB3 allows, gives SB3's HER defaults plus the scale
    plain = make_td3_her(
        gym.make(ENV_ID),
        replay_buffer_kwargs=None,
        reward_scale=2.0,
        policy_kwargs=SMALL,
        buffer_size=100,
    )
    assert plain.replay_buffer.reward_scale == 2.0


def test_step_counts_divide_the_reward_scale_out() -> None:
    model = _filled(10.0, reward_type="sparse")
    adapter = HerValue(model)
    assert adapter.reward == "sparse"
    points = np.zeros((4, 2), dtype=np.float32)
    q_values = adapter.values(points, points, points + 1.0, 1)
    np.testing.assert_allclose(
        adapter.steps(points, points, points + 1.0), sparse_reward_steps(q_values / 10.0, 0.99)
    )


@pytest.mark.parametrize("make", [make_td3_her, make_sac_her])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_a_bad_reward_scale_is_refused(make, bad: float) -> None:
    with pytest.raises(ValueError, match="reward_scale"):
        make(gym.make(ENV_ID), reward_scale=bad, policy_kwargs=SMALL, buffer_size=100)
