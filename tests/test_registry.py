"""Checks every registered id must pass, whatever the task (parametrized over the registry)."""

import gc
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from tests.conftest import ALL_IDS


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_checkers_pass(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_episode_length_and_goal_keys(env_id: str) -> None:
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 100
    obs, info = env.reset(seed=0)
    assert set(obs) >= {"observation", "achieved_goal", "desired_goal"}
    assert "is_success" in info
    steps = 0
    truncated = terminated = False
    while not (truncated or terminated):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
    assert steps == 100 and truncated
    env.close()


def _rollout(env_id: str, seed: int, n_steps: int = 30) -> list:
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(n_steps):
        obs, reward, *_ = env.step(env.action_space.sample())
        trace.extend([obs, reward])
    env.close()
    return trace


def _equal(a: object, b: object) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_rollouts_are_deterministic(env_id: str) -> None:
    first, second, other = _rollout(env_id, 3), _rollout(env_id, 3), _rollout(env_id, 4)
    assert all(_equal(a, b) for a, b in zip(first, second))
    assert not all(_equal(a, b) for a, b in zip(first, other))


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_pickles_mid_episode(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=1)
    env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    action = env.action_space.sample()
    a, b = env.step(action), clone.step(action)
    assert _equal(a[0], b[0]) and a[1] == b[1]
    env.close()
    clone.close()


BAD_ACTIONS = {
    "nan": lambda shape: np.full(shape, np.nan),
    "inf": lambda shape: np.full(shape, np.inf),
    "too long": lambda shape: np.zeros((shape[0] + 1,)),
    "extra axis": lambda shape: np.zeros((1, *shape)),
}


@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("kind", sorted(BAD_ACTIONS))
def test_bad_actions_raise_and_env_stays_usable(env_id: str, kind: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(BAD_ACTIONS[kind](env.action_space.shape))
    env.step(env.action_space.sample())  # the next valid call works
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_out_of_range_actions_are_clipped(env_id: str) -> None:
    clipped, huge = gym.make(env_id), gym.make(env_id)
    clipped.reset(seed=5)
    huge.reset(seed=5)
    # Not a diagonal: unclipped, (100, 0.5) would point almost straight along x.
    a = clipped.step(np.array([1.0, 0.5], dtype=np.float32))
    b = huge.step(np.array([100.0, 0.5], dtype=np.float32))
    assert _equal(a[0], b[0])


@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_batched_compute_reward_equals_per_sample(env_id: str, reward_type: str) -> None:
    env = gym.make(env_id, reward_type=reward_type)
    env.action_space.seed(2)
    base = env.unwrapped
    achieved, desired, step_rewards, infos = [], [], [], []
    env.reset(seed=2)
    for _ in range(12):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        step_rewards.append(reward)
        infos.append(info)
    achieved, desired = np.stack(achieved), np.stack(desired)
    batched = base.compute_reward(achieved, desired, np.array(infos))
    single = [base.compute_reward(a, d, i) for a, d, i in zip(achieved, desired, infos)]
    assert batched.shape == (12,)
    np.testing.assert_array_equal(batched, np.array(single))
    np.testing.assert_array_equal(batched, np.array(step_rewards))
    # Any batch shape works, as SB3's HER calls it with (n_envs, batch, ...).
    grid = base.compute_reward(
        achieved.reshape(3, 4, *achieved.shape[1:]), desired.reshape(3, 4, *desired.shape[1:]), None
    )
    np.testing.assert_array_equal(grid.reshape(-1), batched)
    env.close()


@pytest.mark.parametrize(
    "env_id", [env_id for env_id in ALL_IDS if "Image" in env_id and "Test" not in env_id]
)
def test_an_image_env_left_open_exits_quietly(env_id: str) -> None:
    """An env nobody closed still frees its renderer at exit, before MuJoCo's GL teardown
    (left to the garbage collector, each renderer prints an ignored AttributeError)."""
    script = f"import gymnasium as gym, gym_ptp; gym.make({env_id!r}).reset(seed=0)"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "Exception ignored" not in done.stderr, done.stderr


@pytest.mark.parametrize(
    "env_id", [env_id for env_id in ALL_IDS if "Image" in env_id and "Test" not in env_id]
)
def test_a_collected_image_env_leaves_the_others_frames_intact(env_id: str) -> None:
    """Garbage-collecting one image env (its renderer freed while another env's GL context
    is current) must not change what a live env draws."""
    env = gym.make(env_id)
    before = [env.reset(seed=seed)[0]["observation"] for seed in range(3)]
    other = gym.make(env_id)
    other.reset(seed=0)
    env.reset(seed=0)  # the live env's context is the current one
    del other
    gc.collect()
    after = [env.reset(seed=seed)[0]["observation"] for seed in range(3)]
    for first, again in zip(before, after, strict=True):
        np.testing.assert_array_equal(first, again)
    env.close()
