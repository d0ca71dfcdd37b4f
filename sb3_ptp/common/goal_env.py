"""Goal-environment checks and the TDM reward (paper Section 2.1, Eq. 2)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")

ComputeReward = Callable[[np.ndarray, np.ndarray, Any], np.ndarray]
VectorReward = Callable[[np.ndarray, np.ndarray], np.ndarray]


def vector_reward_dim(env: VecEnv) -> int | None:
    """The number of per-dimension rewards the env gives vectorized TDM through its
    ``vector_reward`` (a latent goal env with true-state rewards), else None."""
    if not env.has_attr("vector_reward_dim"):
        return None
    dim = env.get_attr("vector_reward_dim", indices=[0])[0]
    return None if dim is None else int(dim)


def check_goal_env(env: VecEnv) -> None:
    """Raise a ``ValueError`` unless ``env`` is a goal env usable for relabelling.

    A goal env has a Dict observation space with 1-D Box entries ``observation``,
    ``achieved_goal`` and ``desired_goal`` (the two goals of the same shape) and a
    ``compute_reward(achieved_goal, desired_goal, info)`` that works on batches.
    """
    space = env.observation_space
    if not isinstance(space, spaces.Dict):
        raise ValueError(f"A goal env needs a Dict observation space, got {space}.")
    missing = [key for key in GOAL_KEYS if key not in space.spaces]
    if missing:
        raise ValueError(f"The goal env's observation space lacks the keys {missing}.")
    for key in GOAL_KEYS:
        sub = space.spaces[key]
        if not isinstance(sub, spaces.Box) or len(sub.shape) != 1:
            raise ValueError(f"observation[{key!r}] must be a 1-D Box, got {sub}.")
    goal_shape = space.spaces["desired_goal"].shape
    if space.spaces["achieved_goal"].shape != goal_shape:
        raise ValueError("achieved_goal and desired_goal must have the same shape.")
    try:
        compute_reward = env.get_attr("compute_reward", indices=[0])[0]
    except AttributeError as error:
        raise ValueError(
            "A goal env needs a compute_reward(achieved_goal, desired_goal, info)."
        ) from error
    if env.has_attr("sample_goals"):  # goals the env can reward (a latent env's own)
        goals = np.asarray(env.env_method("sample_goals", 3, indices=[0])[0])
    else:
        goals = np.stack([space.spaces["desired_goal"].sample() for _ in range(3)])
    try:
        rewards = np.asarray(compute_reward(goals, goals[::-1].copy(), [{} for _ in range(3)]))
    except Exception as error:  # any failure means it cannot relabel batches
        raise ValueError(
            "The env's compute_reward failed on a batch of 3 goals; it must accept arrays of "
            f"shape (batch, goal_dim) and a list of info dicts ({error!r})."
        ) from error
    if rewards.shape != (3,):
        raise ValueError(
            f"compute_reward on a batch of 3 goals returned shape {rewards.shape}, expected (3,)."
        )


def tdm_reward(
    achieved_goal: np.ndarray,
    desired_goal: np.ndarray,
    tau: np.ndarray,
    vectorized: bool = True,
    compute_reward: ComputeReward | None = None,
    infos: list[dict[str, Any]] | None = None,
    reward_scale: float = 1.0,
    vector_reward: VectorReward | None = None,
    reward_dim: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """TDM reward ``R(s', g, tau) = -1(tau = 0) d(s', g)`` (paper Eq. 2) and its terminals.

    :param achieved_goal: goals achieved after the transitions, shape (batch, goal_dim)
    :param desired_goal: the (relabelled) goals, shape (batch, goal_dim)
    :param tau: remaining horizons, shape (batch,); the transition is terminal iff tau == 0
    :param vectorized: give one reward per goal dimension, ``-|achieved - desired|``;
        otherwise one scalar reward from ``compute_reward`` (the env's reward, which for a
        dense goal env is the negative distance of Eq. 2)
    :param compute_reward: the env's batched ``compute_reward``, needed unless vectorized
    :param infos: info dicts passed to ``compute_reward`` (empty dicts if None)
    :param reward_scale: factor applied to every reward
    :param vector_reward: for ``vectorized``, the env's per-dimension rewards
        ``(achieved, desired) -> (n, reward_dim)`` instead of ``-|achieved - desired|``
        (a latent goal env's true-state distances)
    :param reward_dim: the number of those rewards (needed with ``vector_reward``)
    :return: rewards, shape (batch, reward_dim) or (batch, 1), float32, zero where
        tau > 0; terminals, shape (batch, 1), float32
    """
    terminal = np.asarray(tau).reshape(-1) == 0
    if vectorized and vector_reward is not None:
        if reward_dim is None:
            raise ValueError("tdm_reward with a vector_reward needs its reward_dim")
        index = np.flatnonzero(terminal)
        rewards = np.zeros((len(terminal), reward_dim), dtype=np.float32)
        if len(index) > 0:
            rewards[index] = vector_reward(achieved_goal[index], desired_goal[index])
    elif vectorized:
        rewards = -np.abs(achieved_goal - desired_goal).astype(np.float32)
        rewards[~terminal] = 0.0
    else:
        if compute_reward is None:
            raise ValueError("The scalar TDM reward needs the env's compute_reward.")
        rewards = np.zeros((len(terminal), 1), dtype=np.float32)
        index = np.flatnonzero(terminal)
        if len(index) > 0:
            info = [infos[i] for i in index] if infos is not None else [{} for _ in index]
            rewards[index, 0] = compute_reward(achieved_goal[index], desired_goal[index], info)
    if reward_scale != 1.0:
        rewards *= reward_scale
    return rewards, terminal.astype(np.float32).reshape(-1, 1)
