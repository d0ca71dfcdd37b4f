"""Shared pieces of the planning tests: a scripted goal-reaching controller."""

import gymnasium as gym
import numpy as np

from gym_ptp import geometry


class GreedyController:
    """Scripted goal-reaching controller: full speed straight at ``desired_goal``."""

    def __init__(self, env: gym.Env) -> None:
        self.observation_space = env.observation_space
        self.action_space = env.action_space

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        delta = obs["desired_goal"] - obs["achieved_goal"]
        norm = np.linalg.norm(delta, axis=-1, keepdims=True)
        return (delta / np.maximum(norm, geometry.MAX_STEP)).astype(np.float32), state
